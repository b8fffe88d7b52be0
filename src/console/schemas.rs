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

use axum::Router;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use cb_actors::contract::ServiceKind;
use cb_actors::memory_service::{StoreState, Stored};
use cb_runtime::wire::{Operation, Uri};
use serde::Deserialize;
use serde_json::{Map, Value, json};

use super::api::{Console, body, refuse, snapshot};

pub fn routes() -> Router<Console> {
    Router::new()
        .route("/api/schemas", get(list))
        .route("/api/schemas/{node}/{name}/graph.svg", get(graph))
        .route("/api/learn", post(learn))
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

async fn list(State(console): State<Console>) -> Response {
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
    axum::Json(Value::Object(stores)).into_response()
}

async fn graph(
    State(console): State<Console>,
    Path((node, name)): Path<(String, String)>,
) -> Response {
    let uri = match store_of(&node) {
        Ok(u) => u,
        Err(refusal) => return refusal,
    };
    if !snapshot(&console).stores.contains(&node) {
        return refuse(
            StatusCode::NOT_FOUND,
            format!("node `{node}` serves no schema store"),
        );
    }
    let state = match console.node.call(&uri, Operation::Get).await {
        Ok(s) => s,
        Err(e) => return refuse(StatusCode::BAD_GATEWAY, format!("{uri}: {e}")),
    };
    let state: StoreState = match serde_json::from_value(state) {
        Ok(s) => s,
        Err(e) => {
            return refuse(
                StatusCode::BAD_GATEWAY,
                format!("{uri} is not a schema store: {e}"),
            );
        }
    };
    match state.schemas.get(&name) {
        None => refuse(
            StatusCode::NOT_FOUND,
            format!("no schema `{name}` in the store of `{node}`"),
        ),
        Some(Stored::Unreadable(why)) => refuse(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("schema `{name}` does not read: {why}"),
        ),
        Some(Stored::Schema(schema)) => match cb_actors::graph::policy_svg(schema) {
            Ok(svg) => ([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response(),
            Err(e) => refuse(
                StatusCode::INTERNAL_SERVER_ERROR,
                format!("cannot draw `{name}`: {e}"),
            ),
        },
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

async fn learn(State(console): State<Console>, bytes: Bytes) -> Response {
    let Learn {
        node,
        run,
        spec,
        direct,
    } = match body(&bytes) {
        Ok(b) => b,
        Err(refusal) => return refusal,
    };
    if !spec.is_object() {
        return refuse(
            StatusCode::UNPROCESSABLE_ENTITY,
            "the spec is a JSON object (docs/SCHEMA_SPEC.md)",
        );
    }
    let learner = match learner_of(&node) {
        Ok(u) => u,
        Err(refusal) => return refusal,
    };
    if !snapshot(&console).learners.contains(&node) {
        return refuse(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("node `{node}` serves no learner (`cb sim ... --store DIR` serves one)"),
        );
    }
    let Ok(run_uri) = Uri::new(&node, "learner", &run) else {
        return refuse(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("`{run}` is not a run name: 1 to 64 letters, digits, `_`, `-` or `.`"),
        );
    };
    // Followed before it starts, so its first states reach the page.
    console.directory.follow_run(&console.node, &run_uri).await;
    let patch = json!({"start": {"run": run, "spec": spec, "direct": direct}});
    match console
        .node
        .call(&learner, Operation::Update { patch })
        .await
    {
        Ok(_) => axum::Json(json!({"uri": run_uri.to_string()})).into_response(),
        // The learner refuses a spec that does not check, with the reason.
        Err(e) => refuse(StatusCode::UNPROCESSABLE_ENTITY, e),
    }
}

async fn stop(
    State(console): State<Console>,
    Path((node, run)): Path<(String, String)>,
) -> Response {
    let learner = match learner_of(&node) {
        Ok(u) => u,
        Err(refusal) => return refusal,
    };
    let patch = json!({ "stop": run });
    match console
        .node
        .call(&learner, Operation::Update { patch })
        .await
    {
        Ok(_) => axum::Json(json!({"stopping": run})).into_response(),
        Err(e) => refuse(StatusCode::UNPROCESSABLE_ENTITY, e),
    }
}
