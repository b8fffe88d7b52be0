//! Schema specs: what a user asks the developmental assembler to learn, as a file (TOML, see
//! `docs/SCHEMA_SPEC.md`) or as the same value in JSON.
//!
//! A spec names, on one robot (resources by their local names, as the robot serves them):
//! - the **state**: the predicates of the stored schemas it uses (`schemas`), of controllers
//!   stated as law text (`state`), and of every primitive the assembler makes (`assemble`);
//! - the **actions**: those schemas as temporally extended actions, laws stated as text
//!   (`actions`), and the assembled ones — every legal primitive of the chosen `potentials` over
//!   the chosen `resources` and their subject-to compositions up to `depth`;
//! - the schema's own **references** (a fixed value, or a search that remembers where it
//!   succeeded); their types come from the feedback they are compared with;
//! - the **goals** as predicate patterns (`**1`), the reward and step cost, the learning
//!   parameters, the episodes and seeds, how runs are judged, and where the ball is placed.
//!
//! [`SchemaSpec::build`] checks all of it against the robot's resources before anything is
//! learned: an unknown resource, an ill-typed law or a bad pattern is refused with the reason
//! and what would fit.

use std::collections::BTreeMap;

use cb_services::learn::{Convergence, LearnConfig, LearnError};
use cb_services::resource::{Role, TypeError};
use cb_services::{
    BoundLaw, ControlLaw, ControllerSpec, PotentialKind, Resource, ResourceName, ResourceSet,
    SignalType, State, StatePattern,
};
use serde::{Deserialize, Serialize};

use crate::assembler::{self, Task};
use crate::contract;
use crate::memory::{
    Action, Element, Provenance, Reference, SCHEMA_VERSION, Schema, SchemaError, Search,
};
use crate::syntax;

mod learning;
pub use learning::{AlgorithmSpec, JudgeSpec, LearningSpec};

/// A schema to learn (see the module documentation). Every field but `name`, `robot` and
/// `goals` has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SchemaSpec {
    pub name: String,
    /// The robot to learn on (`dexter`, `ubot5`): its node's name.
    pub robot: String,
    /// Stored schemas usable as actions; their predicates come first in the state.
    #[serde(default)]
    pub schemas: Vec<String>,
    /// Controllers whose predicates are in the state, each as the text of a one-controller law.
    #[serde(default)]
    pub state: Vec<String>,
    /// Actions stated as law text.
    #[serde(default)]
    pub actions: Vec<ActionSpec>,
    /// Actions (and state) assembled from resources and potentials.
    #[serde(default)]
    pub assemble: Option<AssembleSpec>,
    #[serde(default)]
    pub references: Vec<ReferenceSpec>,
    /// Goal states as patterns over the state (`*` any predicate), for example `**1`.
    pub goals: Vec<String>,
    #[serde(default)]
    pub reward: RewardSpec,
    #[serde(default)]
    pub learning: LearningSpec,
    #[serde(default)]
    pub judge: JudgeSpec,
    /// When the learned schema's own predicate reads converged (its value's maxima, the paper's
    /// |dΦ/dt| < ε); see `cb_services::learn::convergence`.
    #[serde(default)]
    pub convergence: Convergence,
    /// Where each episode puts the ball; by default the robot's table (within the arm's span
    /// when an arm is among the resources).
    #[serde(default)]
    pub placement: Option<PlacementSpec>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionSpec {
    pub name: String,
    pub law: String,
    /// Simulated seconds the action may run (at most [`MAX_ACTION_LIMIT`]); by default the
    /// runner's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limit: Option<f64>,
}

/// The longest time limit an action may have (simulated seconds).
pub const MAX_ACTION_LIMIT: f64 = 60.0;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AssembleSpec {
    /// The robot's resources (and the spec's references) to assemble from.
    pub resources: Vec<String>,
    /// Potentials by name (`hooke`, `manipulability`, `joint_centring`, `harmonic`).
    #[serde(default = "hooke")]
    pub potentials: Vec<String>,
    /// The deepest subject-to composition (1: one controller at a time), 1 to 4.
    #[serde(default = "two")]
    pub depth: usize,
    /// A name for the primitives on each effector (by default the effector's name).
    #[serde(default)]
    pub names: BTreeMap<String, String>,
}

fn hooke() -> Vec<String> {
    vec!["hooke".into()]
}

fn two() -> usize {
    2
}

/// One of the schema's own references: a fixed `value`, or a `search`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceSpec {
    pub name: String,
    /// A resource of the robot whose type this reference has, for a reference that no stated
    /// law compares with a feedback (one only assembled primitives use).
    #[serde(default)]
    pub like: Option<String>,
    #[serde(default)]
    pub value: Option<Vec<f64>>,
    #[serde(default)]
    pub search: Option<SearchSpec>,
}

/// A reference drawn where the `remember`ed resource stood when the schema last succeeded
/// (with probability `recall`, spread by `spread`), else uniformly in `lower..upper`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchSpec {
    pub remember: String,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub spread: f64,
    pub recall: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardSpec {
    /// On reaching a goal (the episode ends there).
    pub goal: f64,
    /// Of every action (a cost when negative).
    pub step: f64,
    /// Actions per episode before it is cut short.
    pub max_actions: usize,
}

impl Default for RewardSpec {
    fn default() -> Self {
        Self {
            goal: 1.0,
            step: -0.1,
            max_actions: 8,
        }
    }
}

/// Uniform ranges of the ball's centre in the world frame (metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlacementSpec {
    pub x: [f64; 2],
    pub y: [f64; 2],
    pub z: f64,
}

impl PlacementSpec {
    /// Finite values within a kilometre, each range low below high.
    pub fn check(&self) -> Result<(), String> {
        let all = [self.x[0], self.x[1], self.y[0], self.y[1], self.z];
        if let Some(v) = all.iter().find(|v| !v.is_finite() || v.abs() > 1e3) {
            return Err(format!(
                "placement: {v} is not a finite number within 1000 m"
            ));
        }
        if self.x[0] >= self.x[1] || self.y[0] >= self.y[1] {
            return Err(format!(
                "placement: each range is [low, high] with low below high, got x {:?}, y {:?}",
                self.x, self.y
            ));
        }
        Ok(())
    }
}

/// How runs are judged, resolved against the schema's states and actions.
#[derive(Clone, Debug, PartialEq)]
pub enum Judge {
    /// The greedy action (an index into the actions) in each of these states.
    Optimal(Vec<(State, usize)>),
    /// The model of a long run of this many episodes.
    Reference { episodes: usize },
}

/// A spec checked and built: the blank schema (nothing learned yet), its task, and how to
/// learn it.
#[derive(Clone, Debug, PartialEq)]
pub struct Built {
    pub schema: Schema,
    pub task: Task,
    pub config: LearnConfig,
    pub judge: Judge,
}

/// Why a spec was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SpecError {
    #[error("not a schema spec: {0}")]
    Parse(String),
    #[error("`{name}` is not a schema name (1 to 64 of A-Z a-z 0-9 _ - .)")]
    Name { name: String },
    #[error("{what}: no resource `{name}` on {robot}; it has {}", known.join(", "))]
    Unknown {
        what: String,
        name: String,
        robot: String,
        known: Vec<String>,
    },
    #[error("{what}: {reason}")]
    Law { what: String, reason: String },
    #[error("{what} must be one controller, not {n}")]
    NotOne { what: String, n: usize },
    #[error(
        "reference `{0}` is compared with no stated law's feedback: give it `like = \"<a resource of the same type>\"`"
    )]
    Untyped(String),
    #[error("reference `{name}` is compared with feedback of two types, {a} and {b}")]
    TwoTypes {
        name: String,
        a: SignalType,
        b: SignalType,
    },
    #[error(
        "unknown potential `{0}`: the potentials are hooke, manipulability, joint_centring, harmonic"
    )]
    Potential(String),
    #[error("goal `{goal}`: {reason}")]
    Goal { goal: String, reason: String },
    #[error("judge: {0}")]
    Judge(String),
    #[error("{0}")]
    Invalid(String),
    #[error("bad learning parameters: {0}")]
    Learning(#[from] LearnError),
    #[error(transparent)]
    Schema(#[from] SchemaError),
}

impl SchemaSpec {
    /// Reads a spec from TOML text.
    pub fn from_toml(text: &str) -> Result<Self, SpecError> {
        toml::from_str(text).map_err(|e| SpecError::Parse(e.to_string()))
    }

    /// Reads a spec from JSON text.
    pub fn from_json(text: &str) -> Result<Self, SpecError> {
        serde_json::from_str(text).map_err(|e| SpecError::Parse(e.to_string()))
    }

    /// Checks the spec against `robot`, the resources the robot serves under their local names,
    /// and builds the blank schema bound to the robot's node (`<robot>/<name>`).
    pub fn build(&self, robot: &ResourceSet) -> Result<Built, SpecError> {
        if cb_runtime::wire::Segment::new(&self.name).is_err() {
            return Err(SpecError::Name {
                name: self.name.clone(),
            });
        }
        let node = self.robot.as_str();
        let local = Local { spec: self, robot };
        // The schema's own references, typed by what their stated laws compare them with.
        let stated: Vec<(String, ControlLaw)> = self
            .state
            .iter()
            .enumerate()
            .map(|(i, text)| {
                Ok((
                    format!("state[{i}]"),
                    local.law(&format!("state[{i}]"), text)?,
                ))
            })
            .chain(self.actions.iter().map(|a| {
                let what = format!("action `{}`", a.name);
                Ok((what.clone(), local.law(&what, &a.law)?))
            }))
            .collect::<Result<_, SpecError>>()?;
        let mut set = robot.clone();
        let mut references = Vec::new();
        for r in &self.references {
            let ty = local.reference_type(r, &stated)?;
            let name = local.name(&format!("reference `{}`", r.name), &r.name)?;
            set.add(Resource::new(name.clone(), Role::Reference, ty))
                .map_err(|e| SpecError::Invalid(format!("reference `{}`: {e}", r.name)))?;
            let search = match &r.search {
                None => None,
                Some(s) => Some(Search {
                    remember: local.resource(&format!("reference `{}`", r.name), &s.remember)?,
                    lower: s.lower.clone(),
                    upper: s.upper.clone(),
                    spread: s.spread,
                    recall: s.recall,
                    memory: Vec::new(),
                }),
            };
            references.push((name, r.value.clone(), search));
        }
        let qualified = contract::qualify(&set, node)
            .map_err(|e| SpecError::Invalid(format!("robot `{node}`: {e}")))?;
        let bind = |what: &str, law: ControlLaw| -> Result<ControlLaw, SpecError> {
            let law = qualify_law(law, node)?;
            BoundLaw::bind(law.clone(), &qualified).map_err(|e| SpecError::Law {
                what: what.to_string(),
                reason: e.to_string(),
            })?;
            Ok(learning_law(law))
        };

        let mut state: Vec<Element> = self
            .schemas
            .iter()
            .map(|name| Element::Schema { name: name.clone() })
            .collect();
        let mut actions: Vec<Action> = self
            .schemas
            .iter()
            .map(|name| Action::Schema { name: name.clone() })
            .collect();
        let (state_laws, action_laws) = stated.split_at(self.state.len());
        for (what, law) in state_laws {
            let law = bind(what, law.clone())?;
            if law.controllers.len() != 1 {
                return Err(SpecError::NotOne {
                    what: what.clone(),
                    n: law.controllers.len(),
                });
            }
            state.push(Element::Controller {
                controller: law.controllers[0].controller.clone(),
            });
        }
        for ((what, law), a) in action_laws.iter().zip(&self.actions) {
            if let Some(limit) = a.limit
                && !(limit > 0.0 && limit <= MAX_ACTION_LIMIT)
            {
                return Err(SpecError::Invalid(format!(
                    "action `{}`: limit is in simulated seconds, above 0 and at most \
                     {MAX_ACTION_LIMIT}, got {limit}",
                    a.name
                )));
            }
            actions.push(Action::Law {
                name: a.name.clone(),
                law: bind(what, law.clone())?,
                limit: a.limit,
            });
        }
        if let Some(assemble) = &self.assemble {
            let (primitives, laws) = local.assemble(assemble, &set)?;
            state.extend(
                primitives
                    .into_iter()
                    .map(|(_, c)| Element::Controller { controller: c }),
            );
            actions.extend(laws.into_iter().map(|(name, law)| Action::Law {
                name,
                law: learning_law(law),
                limit: None,
            }));
        }
        if actions.is_empty() {
            return Err(SpecError::Invalid(
                "the spec defines no action (give `schemas`, `actions` or `assemble`)".into(),
            ));
        }
        let goals = self
            .goals
            .iter()
            .map(|g| {
                let pattern: StatePattern = g.parse().map_err(|e| SpecError::Goal {
                    goal: g.clone(),
                    reason: format!("{e}"),
                })?;
                if pattern.len() != state.len() {
                    return Err(SpecError::Goal {
                        goal: g.clone(),
                        reason: format!(
                            "it has {} predicates but the state has {}",
                            pattern.len(),
                            state.len()
                        ),
                    });
                }
                Ok(pattern)
            })
            .collect::<Result<Vec<_>, _>>()?;
        if goals.is_empty() {
            return Err(SpecError::Invalid("the spec names no goal state".into()));
        }
        let references = references
            .into_iter()
            .map(|(name, value, search)| {
                let resource = qualified
                    .get(&qualified_name(&name, node)?)
                    .expect("added above")
                    .clone();
                Ok(Reference {
                    resource,
                    value,
                    search,
                })
            })
            .collect::<Result<Vec<_>, SpecError>>()?;
        let learning = &self.learning;
        if learning.episodes == 0 || learning.seeds == 0 {
            return Err(SpecError::Invalid(
                "learning.episodes and learning.seeds must be above zero".into(),
            ));
        }
        let config = learning.config()?;
        if !(self.reward.goal.is_finite() && self.reward.step.is_finite())
            || self.reward.max_actions == 0
        {
            return Err(SpecError::Invalid(
                "reward.goal and reward.step must be finite, reward.max_actions above zero".into(),
            ));
        }
        self.convergence.check().map_err(SpecError::Invalid)?;
        let schema = Schema {
            version: SCHEMA_VERSION,
            name: self.name.clone(),
            convergence: self.convergence,
            table: cb_services::learn::Table::new(actions.len()),
            state,
            actions,
            goals: goals.clone(),
            references,
            placement: match self.placement {
                Some(p) => {
                    p.check().map_err(SpecError::Invalid)?;
                    Some(p)
                }
                None => None,
            },
            provenance: Provenance {
                robot: node.into(),
                seed: 0,
                episodes: 0,
                config: LearnConfig::default(),
                transferred_from: None,
            },
        };
        schema.check()?;
        let judge = self.judge(&schema)?;
        Ok(Built {
            task: Task {
                goals,
                goal_reward: self.reward.goal,
                step_reward: self.reward.step,
                max_actions: self.reward.max_actions,
            },
            schema,
            config,
            judge,
        })
    }

    fn judge(&self, schema: &Schema) -> Result<Judge, SpecError> {
        if self.judge.optimal.is_empty() {
            if self.judge.reference_episodes == 0 {
                return Err(SpecError::Judge(
                    "reference_episodes must be above zero".into(),
                ));
            }
            return Ok(Judge::Reference {
                episodes: self.judge.reference_episodes,
            });
        }
        let names: Vec<&str> = schema.actions.iter().map(Action::name).collect();
        self.judge
            .optimal
            .iter()
            .map(|(s, a)| {
                let state: State = s
                    .parse()
                    .map_err(|e| SpecError::Judge(format!("state `{s}`: {e}")))?;
                if state.0.len() != schema.state.len() {
                    return Err(SpecError::Judge(format!(
                        "state `{s}` has {} predicates but the schema's state has {}",
                        state.0.len(),
                        schema.state.len()
                    )));
                }
                let action = names.iter().position(|n| n == a).ok_or_else(|| {
                    SpecError::Judge(format!(
                        "no action `{a}`; the actions are {}",
                        names.join(", ")
                    ))
                })?;
                Ok((state, action))
            })
            .collect::<Result<_, _>>()
            .map(Judge::Optimal)
    }
}

/// A law of a learned schema: the plain quiescence threshold, without the hysteresis live laws
/// have by default (`release = 1`; with it REACHGRAB learned more slowly). The setting is in
/// each law, so a stored schema carries it.
pub fn learning_law(mut law: ControlLaw) -> ControlLaw {
    law.settings.predicates.release = 1.0;
    law
}

/// Names in a spec, local to its robot.
struct Local<'a> {
    spec: &'a SchemaSpec,
    robot: &'a ResourceSet,
}

impl Local<'_> {
    fn known(&self) -> Vec<String> {
        self.robot
            .resources()
            .iter()
            .map(|r| r.name.to_string())
            .chain(self.spec.references.iter().map(|r| r.name.clone()))
            .collect()
    }

    fn unknown(&self, what: &str, name: &str) -> SpecError {
        SpecError::Unknown {
            what: what.to_string(),
            name: name.to_string(),
            robot: self.spec.robot.clone(),
            known: self.known(),
        }
    }

    fn name(&self, what: &str, name: &str) -> Result<ResourceName, SpecError> {
        ResourceName::new(name).map_err(|e| SpecError::Law {
            what: what.to_string(),
            reason: e.to_string(),
        })
    }

    /// A resource of the robot, by its local name, qualified by the robot's node.
    fn resource(&self, what: &str, name: &str) -> Result<ResourceName, SpecError> {
        let n = self.name(what, name)?;
        if self.robot.get(&n).is_none() {
            return Err(self.unknown(what, name));
        }
        qualified_name(&n, &self.spec.robot)
    }

    /// Law text with local names: parsed, and every name known to the robot or the spec.
    fn law(&self, what: &str, text: &str) -> Result<ControlLaw, SpecError> {
        let law = syntax::parse(text).map_err(|e| SpecError::Law {
            what: what.to_string(),
            reason: e.to_string(),
        })?;
        for entry in &law.controllers {
            let c = &entry.controller;
            for n in [Some(&c.feedback), c.reference.as_ref(), Some(&c.effector)]
                .into_iter()
                .flatten()
            {
                let ours = self.spec.references.iter().any(|r| r.name == n.as_str());
                if !ours && self.robot.get(n).is_none() {
                    return Err(self.unknown(what, n.as_str()));
                }
            }
        }
        Ok(law)
    }

    /// A reference's type: that of the resource it is `like`, or of the feedback the stated
    /// laws compare it with.
    fn reference_type(
        &self,
        r: &ReferenceSpec,
        stated: &[(String, ControlLaw)],
    ) -> Result<SignalType, SpecError> {
        let what = format!("reference `{}`", r.name);
        if let Some(like) = &r.like {
            let n = self.name(&what, like)?;
            return match self.robot.get(&n) {
                Some(res) => Ok(res.ty.clone()),
                None => Err(self.unknown(&what, like)),
            };
        }
        let mut ty: Option<SignalType> = None;
        for (_, law) in stated {
            for entry in &law.controllers {
                let c = &entry.controller;
                if c.reference.as_ref().map(ResourceName::as_str) != Some(r.name.as_str()) {
                    continue;
                }
                let Some(feedback) = self.robot.get(&c.feedback) else {
                    continue;
                };
                match &ty {
                    Some(t) if *t != feedback.ty => {
                        return Err(SpecError::TwoTypes {
                            name: r.name.clone(),
                            a: t.clone(),
                            b: feedback.ty.clone(),
                        });
                    }
                    _ => ty = Some(feedback.ty.clone()),
                }
            }
        }
        ty.ok_or_else(|| SpecError::Untyped(r.name.clone()))
    }

    /// The assembled primitives (named) and their compositions up to the depth, over the chosen
    /// resources (with the Jacobians the robot declares among them) and the spec's references.
    #[allow(clippy::type_complexity)]
    fn assemble(
        &self,
        a: &AssembleSpec,
        set: &ResourceSet,
    ) -> Result<(Vec<(String, ControllerSpec)>, Vec<(String, ControlLaw)>), SpecError> {
        if !(1..=4).contains(&a.depth) {
            return Err(SpecError::Invalid(format!(
                "assemble.depth must be 1 to 4, not {}",
                a.depth
            )));
        }
        let potentials = a
            .potentials
            .iter()
            .map(|p| {
                PotentialKind::ALL
                    .into_iter()
                    .find(|k| k.name() == p)
                    .ok_or_else(|| SpecError::Potential(p.clone()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut own = ResourceSet::new();
        let mut chosen = Vec::new();
        for n in &a.resources {
            let name = self.name("assemble.resources", n)?;
            let r = set
                .get(&name)
                .ok_or_else(|| self.unknown("assemble.resources", n))?;
            own.add(r.clone())
                .map_err(|e| SpecError::Invalid(format!("assemble.resources: {e}")))?;
            chosen.push(name);
        }
        for s in &chosen {
            for e in &chosen {
                if set.maps(s, e) {
                    own.declare_jacobian(s, e)
                        .map_err(|e: TypeError| SpecError::Invalid(e.to_string()))?;
                }
            }
        }
        let node = self.spec.robot.as_str();
        let own = contract::qualify(&own, node)
            .map_err(|e| SpecError::Invalid(format!("robot `{node}`: {e}")))?;
        let primitives: Vec<(String, ControllerSpec)> = own
            .legal_controllers(&potentials)
            .into_iter()
            .map(|c| {
                let effector = contract::localize(&c.effector, node)
                    .map(|n| n.to_string())
                    .unwrap_or_else(|_| c.effector.to_string());
                let name = a.names.get(&effector).cloned().unwrap_or(effector);
                (name, c)
            })
            .collect();
        if primitives.is_empty() {
            return Err(SpecError::Invalid(format!(
                "assemble: no legal controller of {} over {}",
                a.potentials.join(", "),
                a.resources.join(", ")
            )));
        }
        let laws = assembler::compositions(&primitives, a.depth, &own);
        Ok((primitives, laws))
    }
}

fn qualified_name(name: &ResourceName, node: &str) -> Result<ResourceName, SpecError> {
    contract::Address::new(node, name.as_str())
        .map(|a| a.name().clone())
        .map_err(|e| SpecError::Invalid(format!("`{name}` on `{node}`: {e}")))
}

/// A law with local names, renamed onto `node`.
fn qualify_law(mut law: ControlLaw, node: &str) -> Result<ControlLaw, SpecError> {
    for entry in &mut law.controllers {
        let c = &mut entry.controller;
        c.feedback = qualified_name(&c.feedback, node)?;
        c.effector = qualified_name(&c.effector, node)?;
        if let Some(r) = &mut c.reference {
            *r = qualified_name(r, node)?;
        }
    }
    Ok(law)
}
