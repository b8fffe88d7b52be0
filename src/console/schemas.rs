//! The console's schema routes (the paper's schema GUI), through the schema stores and learners
//! the network serves (`docs/PROTOCOL.md`):
//!
//! - `GET /api/schemas`: every store's schemas by node, as the store lists them (or why the
//!   store did not answer).
//! - `GET /api/schemas/{node}/{name}/graph.svg`: a stored schema's policy graph, with its
//!   transition probabilities.
//! - `POST /api/learn` `{"node", "run", "spec", "direct"}`: starts learning a schema spec (the
//!   JSON form of docs/SCHEMA_SPEC.md) on that node's learner; the run's states then come as
//!   `learning` events on `/api/events`, and the schema is saved to that node's store.
//! - `POST /api/learn/{node}/{run}/stop`: stops a run after its episode in progress.
//! - `GET /api/specs`: the specs the project ships (`specs/`), as JSON, to start a form from.
//! - `POST /api/specs/read` `{"text"}`: a spec file's text (TOML, or JSON) read and checked for
//!   its form (fields, values), as JSON; a file that does not read is refused with the reason.
//! - `POST /api/schemas/{node}/{name}/evaluate` `{"episodes"}`: runs a stored schema's greedy
//!   policy on fresh episodes through that node's learner (nothing learned); its progress comes
//!   as `learning` events, as a run's.
//! - `GET /api/schemas/{node}/{name}/bindings`: the resources a stored schema and the schemas it
//!   uses name, each with its role, its type where it is served, and the served resources of
//!   that role and type that could take its place.
//! - `POST /api/schemas/{node}/{name}/transfer` `{"new_name", "map": ["FROM=TO", ...]}`: the
//!   schema and those it uses transferred (as `cb schema transfer --map` does: every controller
//!   type-checked against what the network serves) and saved to the same store; nothing is
//!   saved unless all of them fit.

use axum::Router;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use cb_actors::contract::ServiceKind;
use cb_actors::maps::resource_map;
use cb_actors::memory::{self, MemoryError, Schema};
use cb_actors::memory_service::{StoreState, Stored};
use cb_actors::spec::SchemaSpec;
use cb_runtime::wire::{Operation, Uri};
use cb_services::Role;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};

use super::api::{Answer, Console, body, ok, refuse, refused, snapshot};

pub fn routes() -> Router<Console> {
    Router::new()
        .route("/api/schemas", get(list))
        .route("/api/schemas/{node}/{name}/graph.svg", get(graph))
        .route("/api/schemas/{node}/{name}/bindings", get(bindings))
        .route("/api/schemas/{node}/{name}/transfer", post(transfer))
        .route("/api/schemas/{node}/{name}/evaluate", post(evaluate))
        .route("/api/learn", post(learn))
        .route("/api/specs", get(shipped_specs))
        .route("/api/specs/read", post(read_spec))
        .route("/api/learn/{node}/{run}/stop", post(stop))
}

fn store_of(node: &str) -> Result<Uri, Response> {
    Uri::new(node, ServiceKind::Memory.as_str(), "schemas")
        .map_err(|e| refuse(StatusCode::BAD_REQUEST, format!("not a node name: {e}")))
}

fn learner_of(node: &str) -> Result<Uri, Response> {
    Uri::new(node, ServiceKind::Manager.as_str(), "learning")
        .map_err(|e| refuse(StatusCode::BAD_REQUEST, format!("not a node name: {e}")))
}

async fn list(State(console): State<Console>) -> Answer {
    let mut stores = Map::new();
    for node in &snapshot(&console).stores {
        let answer = match store_of(node) {
            Ok(uri) => match console.node.call(&uri, Operation::Get).await {
                Ok(state) => state,
                Err(e) => json!({"error": format!("{uri}: {e}")}),
            },
            Err(_) => continue,
        };
        stores.insert(node.clone(), answer);
    }
    ok(Value::Object(stores))
}

/// The store of `node` as it lists itself.
async fn store_state(console: &Console, node: &str) -> Result<StoreState, Response> {
    let uri = store_of(node)?;
    if !snapshot(console).stores.contains(&node.to_string()) {
        return Err(refuse(
            StatusCode::NOT_FOUND,
            format!("node `{node}` serves no schema store"),
        ));
    }
    let state = console
        .node
        .call(&uri, Operation::Get)
        .await
        .map_err(|e| refuse(StatusCode::BAD_GATEWAY, format!("{uri}: {e}")))?;
    serde_json::from_value(state).map_err(|e| {
        refuse(
            StatusCode::BAD_GATEWAY,
            format!("{uri} is not a schema store: {e}"),
        )
    })
}

/// Reads a schema from a store's listing as [`memory::Load`] does from its directory.
fn loader(state: &StoreState) -> impl Fn(&str) -> Result<Schema, MemoryError> + '_ {
    move |name| match state.schemas.get(name) {
        None => Err(MemoryError::Needed(name.to_string())),
        Some(Stored::Unreadable(reason)) => Err(MemoryError::Corrupt {
            path: std::path::Path::new(&state.dir).join(format!("{name}.schema.json")),
            reason: reason.clone(),
        }),
        Some(Stored::Schema(schema)) => Ok((**schema).clone()),
    }
}

/// The stored schema `name`, or a refusal that says why not.
fn stored<'a>(state: &'a StoreState, node: &str, name: &str) -> Result<&'a Schema, Response> {
    match state.schemas.get(name) {
        None => Err(refuse(
            StatusCode::NOT_FOUND,
            format!("no schema `{name}` in the store of `{node}`"),
        )),
        Some(Stored::Unreadable(why)) => Err(refuse(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("schema `{name}` does not read: {why}"),
        )),
        Some(Stored::Schema(schema)) => Ok(schema),
    }
}

async fn graph(
    State(console): State<Console>,
    Path((node, name)): Path<(String, String)>,
) -> Answer {
    let state = store_state(&console, &node).await?;
    let schema = stored(&state, &node, &name)?;
    match cb_actors::graph::policy_svg(schema) {
        Ok(svg) => Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response()),
        Err(e) => refused(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("cannot draw `{name}`: {e}"),
        ),
    }
}

/// One resource a schema tree names, and what could take its place.
#[derive(Debug, Serialize)]
struct Binding {
    name: String,
    role: Role,
    /// Its type, where it is served.
    #[serde(rename = "type")]
    ty: Option<String>,
    /// The served resources that could take its place: sensors of its type, effectors of its
    /// size (of its role only when it is not served).
    substitutes: Vec<String>,
}

async fn bindings(
    State(console): State<Console>,
    Path((node, name)): Path<(String, String)>,
) -> Answer {
    let state = store_state(&console, &node).await?;
    let schema = stored(&state, &node, &name)?;
    let load = loader(&state);
    let names = memory::bindings_of_tree(schema, &load)
        .map_err(|e| refuse(StatusCode::UNPROCESSABLE_ENTITY, e))?;
    // A name some controller of the tree drives is an effector; any other is a sensor.
    let mut effectors = schema.effectors();
    for used in schema.uses() {
        if let Ok(u) = load(&used) {
            effectors.extend(u.effectors());
        }
    }
    let snap = snapshot(&console);
    let out: Vec<Binding> = names
        .iter()
        .map(|n| {
            let role = if effectors.contains(n) {
                Role::Effector
            } else {
                Role::Feedback
            };
            let fits_role = |r: Role| (r == Role::Effector) == (role == Role::Effector);
            let served = snap.resources.iter().find(|r| r.name == n.as_str());
            let substitutes = snap
                .resources
                .iter()
                .filter(|r| r.name != n.as_str() && fits_role(r.role))
                // A sensor of the same type; an effector of the same size (a law's effector
                // may take another chain's configuration: the transfer's type check decides).
                .filter(|r| {
                    served.is_none_or(|s| {
                        if role == Role::Effector {
                            s.signal.dim() == r.signal.dim()
                        } else {
                            s.signal == r.signal
                        }
                    })
                })
                .map(|r| r.name.clone())
                .collect();
            Binding {
                name: n.to_string(),
                role,
                ty: served.map(|s| s.ty.clone()),
                substitutes,
            }
        })
        .collect();
    ok(json!({ "bindings": out }))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Transfer {
    new_name: String,
    #[serde(default)]
    map: Vec<String>,
}

async fn transfer(
    State(console): State<Console>,
    Path((node, name)): Path<(String, String)>,
    bytes: Bytes,
) -> Answer {
    let Transfer { new_name, map } = body(&bytes)?;
    let state = store_state(&console, &node).await?;
    let schema = stored(&state, &node, &name)?;
    if state.schemas.contains_key(&new_name) {
        return refused(
            StatusCode::CONFLICT,
            format!("the store of `{node}` already has a schema `{new_name}`"),
        );
    }
    let load = loader(&state);
    let renames = memory::bindings_of_tree(schema, &load)
        .map_err(|e| e.to_string())
        .and_then(|b| resource_map(&map, &b).map_err(|e| e.to_string()))
        .map_err(|why| refuse(StatusCode::UNPROCESSABLE_ENTITY, why))?;
    let resources = snapshot(&console).resource_set();
    let transferred = memory::transfer_tree(&load, &name, &new_name, &renames, &resources)
        .map_err(|e| refuse(StatusCode::UNPROCESSABLE_ENTITY, e))?;
    let Ok(uri) = store_of(&node) else {
        return refused(StatusCode::BAD_REQUEST, "not a node name");
    };
    let mut saved = Vec::new();
    for t in transferred {
        let patch = json!({ "save": t });
        if let Err(e) = console.node.call(&uri, Operation::Update { patch }).await {
            return refused(
                StatusCode::BAD_GATEWAY,
                format!(
                    "{uri} did not save `{}` (saved before it: {saved:?}): {e}",
                    t.name
                ),
            );
        }
        saved.push(t.name);
    }
    ok(json!({ "saved": saved }))
}

async fn shipped_specs() -> Answer {
    let specs: Map<String, Value> = cb_sim::specs::SHIPPED
        .iter()
        .filter_map(|(name, _)| {
            let spec = cb_sim::specs::shipped(name)?;
            Some((name.to_string(), serde_json::to_value(spec).ok()?))
        })
        .collect();
    ok(specs)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecText {
    text: String,
}

async fn read_spec(bytes: Bytes) -> Answer {
    let SpecText { text } = body(&bytes)?;
    let read = if text.trim_start().starts_with('{') {
        SchemaSpec::from_json(&text)
    } else {
        SchemaSpec::from_toml(&text)
    };
    match read {
        Ok(spec) => ok(spec),
        Err(e) => refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("not a schema spec: {e}"),
        ),
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Evaluate {
    episodes: u64,
}

async fn evaluate(
    State(console): State<Console>,
    Path((node, name)): Path<(String, String)>,
    bytes: Bytes,
) -> Answer {
    let Evaluate { episodes } = body(&bytes)?;
    let state = store_state(&console, &node).await?;
    stored(&state, &node, &name)?;
    let learner = learner_of(&node)?;
    if !snapshot(&console).learners.contains(&node) {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("node `{node}` serves no learner to run `{name}` on"),
        );
    }
    // One evaluation of a schema at a time from this console; its name says what it runs.
    let run = format!("{name}.greedy");
    let Ok(run_uri) = Uri::new(&node, "learner", &run) else {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("`{name}` makes no run name"),
        );
    };
    let following = console.directory.follow_run(&console.node, &run_uri).await;
    let patch =
        json!({"evaluate": {"run": run, "schema": name, "episodes": episodes, "direct": true}});
    let started = console
        .node
        .call(&learner, Operation::Update { patch })
        .await;
    // The learner refuses a run still going, or a number of episodes out of range.
    answer_run(started, following, &run_uri)
}

/// The answer to a run's start: its URI, or the learner's refusal (and the run is not followed).
fn answer_run(
    started: Result<Value, cb_runtime::node::NodeError>,
    following: Option<tokio::task::AbortHandle>,
    uri: &Uri,
) -> Answer {
    match started {
        Ok(_) => ok(json!({ "uri": uri.to_string() })),
        Err(e) => {
            if let Some(task) = following {
                task.abort();
            }
            refused(StatusCode::UNPROCESSABLE_ENTITY, e)
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Learn {
    node: String,
    run: String,
    /// The spec as JSON; the learner checks it.
    spec: Value,
    /// Episodes on the direct path (the same episodes bit for bit, faster) instead of as actor
    /// trees.
    #[serde(default)]
    direct: bool,
}

async fn learn(State(console): State<Console>, bytes: Bytes) -> Answer {
    let Learn {
        node,
        run,
        spec,
        direct,
    } = body(&bytes)?;
    if !spec.is_object() {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            "the spec is a JSON object (docs/SCHEMA_SPEC.md)",
        );
    }
    let learner = learner_of(&node)?;
    if !snapshot(&console).learners.contains(&node) {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("node `{node}` serves no learner (`cb sim ... --store DIR` serves one)"),
        );
    }
    let Ok(run_uri) = Uri::new(&node, "learner", &run) else {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("`{run}` is not a run name: 1 to 64 letters, digits, `_`, `-` or `.`"),
        );
    };
    // Followed before it starts, so its first states reach the page.
    let following = console.directory.follow_run(&console.node, &run_uri).await;
    let patch = json!({"start": {"run": run, "spec": spec, "direct": direct}});
    let started = console
        .node
        .call(&learner, Operation::Update { patch })
        .await;
    // The learner refuses a spec that does not check, with the reason.
    answer_run(started, following, &run_uri)
}

async fn stop(State(console): State<Console>, Path((node, run)): Path<(String, String)>) -> Answer {
    let learner = learner_of(&node)?;
    let patch = json!({ "stop": run });
    match console
        .node
        .call(&learner, Operation::Update { patch })
        .await
    {
        Ok(_) => ok(json!({"stopping": run})),
        Err(e) => refused(StatusCode::UNPROCESSABLE_ENTITY, e),
    }
}
