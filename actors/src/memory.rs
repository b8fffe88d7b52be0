//! Long-term memory: schemas (learned programs) on disk, one human-readable, versioned JSON file
//! per schema, and their transfer to other resources.
//!
//! A [`Schema`] holds what it was built from (the controllers whose predicates form its state,
//! its actions — control laws or other schemas —, its goal states), what it learned (the action
//! values and transition counts, [`Table`]) and where it came from ([`Provenance`]).
//!
//! [`SchemaStore`] keeps them in a directory as `<name>.schema.json`. Writes are atomic: the new
//! file is written beside the old one under a hidden temporary name, flushed to disk, and renamed
//! over it (then the directory is flushed), so a crash at any moment leaves the old schema or the
//! new one, never a mix; leftover temporary files are ignored, and removed when the store is
//! opened once they are an hour old. A file that does not read (hand
//! edits, another version) is listed with the reason and never touched.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use cb_runtime::wire::{Segment, WireError};
use cb_services::learn::{Convergence, LearnConfig, Table};
use cb_services::resource::TypeError;
use cb_services::{
    ControlLaw, ControllerSpec, Resource, ResourceName, ResourceSet, State, StatePattern,
};
use serde::{Deserialize, Serialize};

/// The version of the schema file format.
pub const SCHEMA_VERSION: u32 = 2;

const SUFFIX: &str = ".schema.json";

/// How deep schemas may use schemas (a deeper chain is taken for a cycle).
pub const MAX_DEPTH: usize = 8;

/// One action of a schema.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Action {
    /// A control law (a primitive or a subject-to composition), run until nothing in it is
    /// active, the state changes, or `limit` simulated seconds (the runner's default when
    /// `None`; a drive across a room takes longer than a reach).
    Law {
        name: String,
        law: ControlLaw,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        limit: Option<f64>,
    },
    /// Another stored schema, run as a temporally extended action.
    Schema { name: String },
}

impl Action {
    pub fn name(&self) -> &str {
        match self {
            Self::Law { name, .. } | Self::Schema { name } => name,
        }
    }
}

/// One component of a schema's state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Element {
    /// A controller's predicate: `-` while its stimulus is absent; otherwise `X` until it has
    /// run in the episode, then the predicate it ended its latest run with.
    Controller { controller: ControllerSpec },
    /// A stored schema's predicate, from the convergence of its value: `X` until it has run;
    /// then `1` in its own state now if that is a goal or another maximum of its value (no
    /// action likely to reach a higher value), `0` if some action is likely to climb, `-` if
    /// it never saw the state (`cb_services::learn::convergence`, thresholds in
    /// [`Schema::convergence`]).
    Schema { name: String },
}

/// A reference a schema's laws set themselves: an image centre, a grip force, a saccade target.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reference {
    pub resource: Resource,
    /// A fixed value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<Vec<f64>>,
    /// Or a target drawn anew each time an action uses it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub search: Option<Search>,
}

/// A reference drawn where the schema has reached its goal before (SEARCH's saccades to where
/// the cue was seen), else uniformly over a prior box.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Search {
    /// What to remember at a goal: the feedback this reference is a target for.
    pub remember: ResourceName,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// Half-width of the uniform jitter around a remembered value.
    pub spread: f64,
    /// Probability of a draw from memory (when it holds any) rather than from the prior.
    pub recall: f64,
    /// Values of `remember` at goals so far, the newest last (at most [`MEMORY`]).
    #[serde(default)]
    pub memory: Vec<Vec<f64>>,
}

/// How many goal values a [`Search`] keeps.
pub const MEMORY: usize = 64;

impl Search {
    /// Remembers `value`, dropping the oldest beyond [`MEMORY`].
    pub fn remember(&mut self, value: Vec<f64>) {
        self.memory.push(value);
        if self.memory.len() > MEMORY {
            self.memory.remove(0);
        }
    }
}

/// Where a schema came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    pub robot: String,
    pub seed: u64,
    pub episodes: u64,
    pub config: LearnConfig,
    /// The schema it was transferred from, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transferred_from: Option<String>,
}

/// A learned program (see the module documentation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Schema {
    pub version: u32,
    pub name: String,
    /// The controllers and schemas whose predicates, in this order, form the state.
    pub state: Vec<Element>,
    pub actions: Vec<Action>,
    /// Goal states (`1` converged, `0` active, `-` absent, `X` not running, `*` any).
    pub goals: Vec<StatePattern>,
    /// The references the schema's laws set themselves (image centres, saccade targets), with
    /// their types and values: they travel with the schema, and a transfer type-checks them too.
    #[serde(default)]
    pub references: Vec<Reference>,
    /// When this schema's own predicate reads converged, for the schemas that use it (absent:
    /// the defaults); see `cb_services::learn::convergence`.
    #[serde(default, skip_serializing_if = "Convergence::is_default")]
    pub convergence: Convergence,
    /// Where its episodes put the ball (its robot's world frame), when its spec said
    /// (`placement`); absent: the robot's own. A transfer drops it: another robot, another
    /// world.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub placement: Option<crate::spec::PlacementSpec>,
    pub table: Table,
    pub provenance: Provenance,
}

/// What a schema file cannot promise and [`Schema::check`] finds wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SchemaError {
    #[error("version {0} is not {SCHEMA_VERSION}")]
    Version(u32),
    #[error(transparent)]
    Name(#[from] WireError),
    #[error("it defines no action")]
    NoActions,
    #[error("its table has {table} actions but it defines {defined}")]
    Table { table: usize, defined: usize },
    #[error("reference {name} needs a value or a search of {dim} finite numbers each")]
    Reference { name: ResourceName, dim: usize },
    #[error("the values of state {0} do not fit the schema")]
    Values(State),
    #[error("{0}")]
    Convergence(String),
    #[error("{0}")]
    Placement(String),
}

/// Why a schema could not be stored, read or transferred.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MemoryError {
    #[error("`{0}` is not a schema name (1 to 64 of A-Z a-z 0-9 _ - .)")]
    Name(String),
    #[error("no schema `{0}` in the store")]
    Missing(String),
    /// A schema that another one uses is not in the store.
    #[error("no schema `{0}` in the store (learn or transfer it first)")]
    Needed(String),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a schema: {reason}")]
    Corrupt { path: PathBuf, reason: String },
    #[error("{path}: not a schema: {source}")]
    Invalid {
        path: PathBuf,
        #[source]
        source: SchemaError,
    },
    #[error("{path}: schema format version {found}, this program reads version {SCHEMA_VERSION}")]
    Version { path: PathBuf, found: u32 },
    #[error("`{name}`: its table has {table} actions but it defines {defined}")]
    Shape {
        name: String,
        table: usize,
        defined: usize,
    },
    #[error("`{0}` uses schemas more than {MAX_DEPTH} deep (a cycle?)")]
    Cycle(String),
    /// The reason is in the message, not a `source`, so a chain printed whole says it once.
    #[error("transfer: controller {controller} does not fit its new resources: {reason}")]
    Transfer {
        controller: String,
        reason: Box<TypeError>,
    },
}

impl Schema {
    /// The effectors its controllers drive, sorted, once each.
    pub fn effectors(&self) -> Vec<ResourceName> {
        let mut names: Vec<ResourceName> = self.controllers().map(|c| c.effector.clone()).collect();
        names.sort();
        names.dedup();
        names
    }

    /// Every resource the schema names.
    pub fn bindings(&self) -> Vec<ResourceName> {
        let mut names: Vec<ResourceName> = self
            .controllers()
            .flat_map(|c| {
                [Some(&c.feedback), c.reference.as_ref(), Some(&c.effector)]
                    .into_iter()
                    .flatten()
                    .cloned()
            })
            .collect();
        names.sort();
        names.dedup();
        names
    }

    fn controllers(&self) -> impl Iterator<Item = &ControllerSpec> {
        self.state
            .iter()
            .filter_map(|e| match e {
                Element::Controller { controller } => Some(controller),
                Element::Schema { .. } => None,
            })
            .chain(self.actions.iter().flat_map(|a| match a {
                Action::Law { law, .. } => law.controllers.iter().map(|e| &e.controller).collect(),
                Action::Schema { .. } => Vec::new(),
            }))
    }

    /// The schemas it uses, as actions or state.
    pub fn uses(&self) -> Vec<String> {
        let mut out: Vec<String> = self
            .actions
            .iter()
            .filter_map(|a| match a {
                Action::Schema { name } => Some(name.clone()),
                Action::Law { .. } => None,
            })
            .chain(self.state.iter().filter_map(|e| match e {
                Element::Schema { name } => Some(name.clone()),
                Element::Controller { .. } => None,
            }))
            .collect();
        out.sort();
        out.dedup();
        out
    }

    /// Renames the schemas it uses.
    pub fn rename_uses(&mut self, map: &BTreeMap<String, String>) {
        let swap = |n: &mut String| {
            if let Some(to) = map.get(n) {
                *n = to.clone();
            }
        };
        for a in &mut self.actions {
            if let Action::Schema { name } = a {
                swap(name);
            }
        }
        for e in &mut self.state {
            if let Element::Schema { name } = e {
                swap(name);
            }
        }
    }

    /// Checks what a file cannot promise: its version, and a table that fits its actions.
    pub fn check(&self) -> Result<(), SchemaError> {
        if self.version != SCHEMA_VERSION {
            return Err(SchemaError::Version(self.version));
        }
        Segment::new(&self.name)?;
        if self.actions.is_empty() {
            return Err(SchemaError::NoActions);
        }
        self.convergence.check().map_err(SchemaError::Convergence)?;
        if let Some(p) = &self.placement {
            p.check().map_err(SchemaError::Placement)?;
        }
        if self.table.actions != self.actions.len() {
            return Err(SchemaError::Table {
                table: self.table.actions,
                defined: self.actions.len(),
            });
        }
        for r in &self.references {
            let n = r.resource.ty.dim();
            let fits = |v: &[f64]| v.len() == n && v.iter().all(|x| x.is_finite());
            let ok = match (&r.value, &r.search) {
                (Some(v), None) => fits(v),
                (None, Some(s)) => {
                    fits(&s.lower)
                        && fits(&s.upper)
                        && s.memory.iter().all(|m| fits(m))
                        && s.spread.is_finite()
                        && (0.0..=1.0).contains(&s.recall)
                }
                _ => false,
            };
            if !ok {
                return Err(SchemaError::Reference {
                    name: r.resource.name.clone(),
                    dim: n,
                });
            }
        }
        if let Some((s, _)) = self
            .table
            .values
            .iter()
            .find(|(s, v)| v.len() != self.actions.len() || s.0.len() != self.state.len())
        {
            return Err(SchemaError::Values(s.clone()));
        }
        Ok(())
    }

    /// The schema with its resources renamed by `map` (names not in it stay) and every
    /// controller type-checked against `resources` plus the schema's own references: the same
    /// learned values on other resources, or an error that names the controller that does not
    /// fit.
    pub fn transfer(
        &self,
        name: &str,
        map: &BTreeMap<ResourceName, ResourceName>,
        resources: &ResourceSet,
    ) -> Result<Schema, MemoryError> {
        Segment::new(name).map_err(|_| MemoryError::Name(name.to_string()))?;
        let rename = |n: &ResourceName| map.get(n).cloned().unwrap_or_else(|| n.clone());
        let mut resources = resources.clone();
        let references: Vec<Reference> = self
            .references
            .iter()
            .map(|r| Reference {
                resource: Resource::new(
                    rename(&r.resource.name),
                    r.resource.role,
                    r.resource.ty.clone(),
                ),
                value: r.value.clone(),
                search: r.search.clone().map(|s| Search {
                    remember: rename(&s.remember),
                    ..s
                }),
            })
            .collect();
        for r in &references {
            if resources.get(&r.resource.name).is_none() {
                resources
                    .add(r.resource.clone())
                    .map_err(|e| MemoryError::Transfer {
                        controller: r.resource.name.to_string(),
                        reason: Box::new(e),
                    })?;
            }
        }
        let swap = |c: &ControllerSpec| ControllerSpec {
            potential: c.potential,
            feedback: rename(&c.feedback),
            reference: c.reference.as_ref().map(rename),
            effector: rename(&c.effector),
        };
        let mut out = self.clone();
        out.name = name.to_string();
        out.references = references;
        out.state = self
            .state
            .iter()
            .map(|e| match e {
                Element::Controller { controller } => Element::Controller {
                    controller: swap(controller),
                },
                Element::Schema { name } => Element::Schema { name: name.clone() },
            })
            .collect();
        for a in &mut out.actions {
            if let Action::Law { law, .. } = a {
                for e in &mut law.controllers {
                    e.controller = swap(&e.controller);
                }
            }
        }
        for c in out.controllers() {
            resources.check(c).map_err(|reason| MemoryError::Transfer {
                controller: crate::syntax::print_controller(c),
                reason: Box::new(reason),
            })?;
        }
        out.provenance.transferred_from = Some(self.name.clone());
        // A placement is in the old robot's world.
        out.placement = None;
        Ok(out)
    }
}

/// A summary of a stored schema, or why its file does not read.
#[derive(Debug)]
pub struct Listed {
    pub name: String,
    pub path: PathBuf,
    pub schema: Result<Schema, MemoryError>,
}

/// Schemas in a directory (see the module documentation).
#[derive(Clone, Debug)]
pub struct SchemaStore {
    dir: PathBuf,
}

static NEXT_TEMP: AtomicU64 = AtomicU64::new(0);

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> MemoryError + '_ {
    move |source| MemoryError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl SchemaStore {
    /// How old a save's temporary file must be to count as abandoned: a save writes and
    /// renames its own within milliseconds, so one an hour old belongs to a process that died.
    pub const ABANDONED: std::time::Duration = std::time::Duration::from_secs(3600);

    /// The store in `dir`, created if needed. Temporary files of saves that were interrupted
    /// (their process killed) and are older than [`ABANDONED`](Self::ABANDONED) are removed;
    /// anything else in the directory is left as it is.
    pub fn open(dir: impl Into<PathBuf>) -> Result<Self, MemoryError> {
        let dir = dir.into();
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let store = Self { dir };
        store.remove_abandoned();
        Ok(store)
    }

    /// Removes the abandoned temporaries (see [`open`](Self::open)); errors leave them be.
    fn remove_abandoned(&self) {
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return;
        };
        let marker = format!("{SUFFIX}.tmp.");
        for entry in entries.flatten() {
            let name = entry.file_name();
            let is_temp = name
                .to_str()
                .is_some_and(|n| n.starts_with('.') && n.contains(&marker));
            let old = || {
                entry
                    .metadata()
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .is_some_and(|age| age > Self::ABANDONED)
            };
            if is_temp && old() {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn path(&self, name: &str) -> Result<PathBuf, MemoryError> {
        Segment::new(name).map_err(|_| MemoryError::Name(name.to_string()))?;
        Ok(self.dir.join(format!("{name}{SUFFIX}")))
    }

    /// Saves `schema` atomically, replacing one of the same name.
    pub fn save(&self, schema: &Schema) -> Result<PathBuf, MemoryError> {
        self.save_with(schema, |file, bytes| file.write_all(bytes))
    }

    /// [`save`](Self::save) with the write itself injected (tests crash it half-way).
    fn save_with(
        &self,
        schema: &Schema,
        write: impl FnOnce(&mut std::fs::File, &[u8]) -> std::io::Result<()>,
    ) -> Result<PathBuf, MemoryError> {
        let path = self.path(&schema.name)?;
        schema.check().map_err(|source| MemoryError::Invalid {
            path: path.clone(),
            source,
        })?;
        let mut text = serde_json::to_string_pretty(schema).expect("schemas serialize");
        text.push('\n');
        let temp = self.dir.join(format!(
            ".{}{SUFFIX}.tmp.{}.{}",
            schema.name,
            std::process::id(),
            NEXT_TEMP.fetch_add(1, Ordering::Relaxed)
        ));
        let result = (|| {
            let mut file = std::fs::File::create(&temp).map_err(io(&temp))?;
            write(&mut file, text.as_bytes()).map_err(io(&temp))?;
            file.sync_all().map_err(io(&temp))?;
            std::fs::rename(&temp, &path).map_err(io(&path))?;
            // The rename is durable once the directory is.
            if let Ok(dir) = std::fs::File::open(&self.dir) {
                let _ = dir.sync_all();
            }
            Ok(path.clone())
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&temp);
        }
        result
    }

    /// Reads and checks one schema.
    pub fn load(&self, name: &str) -> Result<Schema, MemoryError> {
        let path = self.path(name)?;
        if !path.exists() {
            return Err(MemoryError::Missing(name.to_string()));
        }
        read(&path)
    }

    /// [`load`](Self::load) for a schema that another one uses: a missing one is
    /// [`MemoryError::Needed`].
    pub fn load_used(&self, name: &str) -> Result<Schema, MemoryError> {
        self.load(name).map_err(|e| match e {
            MemoryError::Missing(name) => MemoryError::Needed(name),
            e => e,
        })
    }

    /// Every resource `schema` and the schemas it uses (from this store, all the way down) name,
    /// sorted, once each.
    pub fn bindings_of_tree(&self, schema: &Schema) -> Result<Vec<ResourceName>, MemoryError> {
        bindings_of_tree(schema, &|name| self.load_used(name))
    }

    /// Every schema file, sorted by name, each read or with the reason it does not read.
    pub fn list(&self) -> Result<Vec<Listed>, MemoryError> {
        let mut out = Vec::new();
        for entry in std::fs::read_dir(&self.dir).map_err(io(&self.dir))? {
            let entry = entry.map_err(io(&self.dir))?;
            let file = entry.file_name();
            let Some(file) = file.to_str() else { continue };
            // Hidden files are temporaries of saves in progress or interrupted.
            let Some(name) = file.strip_suffix(SUFFIX).filter(|_| !file.starts_with('.')) else {
                continue;
            };
            let path = entry.path();
            out.push(Listed {
                name: name.to_string(),
                schema: read(&path),
                path,
            });
        }
        out.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(out)
    }

    /// Transfers `name` and, recursively, every schema it uses (see [`Schema::transfer`]): the
    /// root is stored as `new_name` and each schema it uses as `<new_name>.<used>`, renamed in
    /// the schemas that use it. Nothing is stored unless every one of them fits.
    pub fn transfer_tree(
        &self,
        name: &str,
        new_name: &str,
        map: &BTreeMap<ResourceName, ResourceName>,
        resources: &ResourceSet,
    ) -> Result<Vec<Schema>, MemoryError> {
        let out = transfer_tree(&|n| self.load(n), name, new_name, map, resources)?;
        for s in &out {
            self.save(s)?;
        }
        Ok(out)
    }

    /// Deletes a schema.
    pub fn remove(&self, name: &str) -> Result<(), MemoryError> {
        let path = self.path(name)?;
        if !path.exists() {
            return Err(MemoryError::Missing(name.to_string()));
        }
        std::fs::remove_file(&path).map_err(io(&path))
    }
}

/// Reads a schema by name: from a store on disk, or from the listing a store serves.
pub type Load<'a> = dyn Fn(&str) -> Result<Schema, MemoryError> + 'a;

/// Every resource `schema` and the schemas it uses (read by `load`, all the way down) name,
/// sorted, once each.
pub fn bindings_of_tree(schema: &Schema, load: &Load) -> Result<Vec<ResourceName>, MemoryError> {
    let mut out = schema.bindings();
    let mut todo = schema.uses();
    let mut seen = std::collections::BTreeSet::new();
    while let Some(name) = todo.pop() {
        if !seen.insert(name.clone()) {
            continue;
        }
        let used = load(&name)?;
        out.extend(used.bindings());
        todo.extend(used.uses());
    }
    out.sort();
    out.dedup();
    Ok(out)
}

/// Transfers `name` (read by `load`) and, recursively, every schema it uses (see
/// [`Schema::transfer`]): the root becomes `new_name` and each schema it uses
/// `<new_name>.<used>`, renamed in the schemas that use it. Nothing is stored: the caller saves
/// them all, or none if this fails.
pub fn transfer_tree(
    load: &Load,
    name: &str,
    new_name: &str,
    map: &BTreeMap<ResourceName, ResourceName>,
    resources: &ResourceSet,
) -> Result<Vec<Schema>, MemoryError> {
    let mut out = Vec::new();
    transfer_into(load, name, new_name, map, resources, &mut out, 0)?;
    Ok(out)
}

fn transfer_into(
    load: &Load,
    name: &str,
    new_name: &str,
    map: &BTreeMap<ResourceName, ResourceName>,
    resources: &ResourceSet,
    out: &mut Vec<Schema>,
    depth: usize,
) -> Result<(), MemoryError> {
    if depth > MAX_DEPTH {
        return Err(MemoryError::Cycle(name.to_string()));
    }
    let schema = load(name)?;
    let mut renames = BTreeMap::new();
    for used in schema.uses() {
        let root = new_name.split('.').next().unwrap_or(new_name);
        let sub = format!("{root}.{}", used.rsplit('.').next().unwrap_or(&used));
        transfer_into(load, &used, &sub, map, resources, out, depth + 1)?;
        renames.insert(used, sub);
    }
    let mut t = schema.transfer(new_name, map, resources)?;
    t.rename_uses(&renames);
    out.push(t);
    Ok(())
}

fn read(path: &Path) -> Result<Schema, MemoryError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    let corrupt = |reason: String| MemoryError::Corrupt {
        path: path.to_path_buf(),
        reason,
    };
    // The version first, so a file of another version says so rather than failing on a field.
    let value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| corrupt(e.to_string()))?;
    match value.get("version").and_then(serde_json::Value::as_u64) {
        Some(v) if v == u64::from(SCHEMA_VERSION) => {}
        Some(v) => {
            return Err(MemoryError::Version {
                path: path.to_path_buf(),
                found: u32::try_from(v).unwrap_or(u32::MAX),
            });
        }
        None => return Err(corrupt("it has no `version`".into())),
    }
    let schema: Schema = serde_json::from_value(value).map_err(|e| corrupt(e.to_string()))?;
    schema.check().map_err(|source| MemoryError::Invalid {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(schema)
}

#[cfg(test)]
mod tests;
