//! The console's set-points: settable references served through the law managers.
//!
//! - `POST /api/references` `{"name", "like", "value"}`: serves a settable reference (a
//!   set-point) of the type of the sensor `like`, through the law manager of that sensor's node.
//! - `PUT /api/references/{node}/{name}` `{"value"}`: sets it; `DELETE` withdraws it.

use axum::Router;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::Response;
use axum::routing::{post, put};
use cb_actors::contract::ServiceKind;
use cb_runtime::wire::{Operation, Uri};
use cb_services::Role;
use serde::Deserialize;
use serde_json::json;

use super::api::{Answer, Console, body, ok, refuse, refused, snapshot};
use super::directory::Snapshot;

pub fn routes() -> Router<Console> {
    Router::new()
        .route("/api/references", post(new_reference))
        .route(
            "/api/references/{node}/{name}",
            put(set_reference).delete(remove_reference),
        )
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NewReference {
    name: String,
    /// A sensor whose type the reference takes (and on whose node it is served).
    like: String,
    value: Vec<f64>,
}

async fn new_reference(State(console): State<Console>, bytes: Bytes) -> Answer {
    let NewReference { name, like, value } = body(&bytes)?;
    let snapshot = snapshot(&console);
    let Some(sensor) = snapshot
        .resources
        .iter()
        .find(|r| r.name == like && r.role != Role::Effector)
    else {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("no sensor named `{like}` is served"),
        );
    };
    if let Err(e) = cb_services::Signal::new(sensor.signal.clone(), value.clone()) {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("a value for `{like}` ({}): {e}", sensor.ty),
        );
    }
    let node = sensor
        .name
        .split('/')
        .next()
        .unwrap_or_default()
        .to_string();
    if !snapshot.managers.contains(&node) {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("node `{node}` serves no law manager to serve the reference on"),
        );
    }
    let uri = match Uri::new(&node, ServiceKind::Reference.as_str(), &name) {
        Ok(u) => u,
        Err(_) => {
            return refused(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!(
                    "`{name}` is not a reference name: 1 to 64 letters, digits, `_`, `-` or `.`"
                ),
            );
        }
    };
    if snapshot
        .resources
        .iter()
        .any(|r| r.name == format!("{node}/{name}"))
    {
        return refused(
            StatusCode::CONFLICT,
            format!("`{node}/{name}` is already served: choose another name"),
        );
    }
    let manager =
        crate::live::manager_of(&node).map_err(|e| refuse(StatusCode::UNPROCESSABLE_ENTITY, e))?;
    let patch = json!({"reference": {"name": name, "type": sensor.signal, "value": value}});
    if let Err(e) = console
        .node
        .call(&manager, Operation::Update { patch })
        .await
    {
        return refused(StatusCode::BAD_GATEWAY, format!("{manager}: {e}"));
    }
    // The manager serves it after its reply: wait until it answers, or says why not.
    let deadline = tokio::time::Instant::now() + std::time::Duration::from_secs(5);
    loop {
        if console.node.call(&uri, Operation::Get).await.is_ok() {
            return ok(json!({"uri": uri.to_string(), "name": format!("{node}/{name}")}));
        }
        if let Ok(listing) = console.node.call(&manager, Operation::Get).await
            && let Ok(listing) = serde_json::from_value::<cb_actors::manager::ManagerState>(listing)
            && let Some(error) = listing.errors.get(&name)
        {
            return refused(StatusCode::UNPROCESSABLE_ENTITY, error);
        }
        if tokio::time::Instant::now() > deadline {
            return refused(
                StatusCode::GATEWAY_TIMEOUT,
                format!("{uri} was not served within 5 s"),
            );
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ReferenceValue {
    value: Vec<f64>,
}

/// The URI of the reference `node`/`name` if it is served.
fn served_reference(snapshot: &Snapshot, node: &str, name: &str) -> Result<Uri, Response> {
    let uri = Uri::new(node, ServiceKind::Reference.as_str(), name).map_err(|e| {
        refuse(
            StatusCode::BAD_REQUEST,
            format!("not a reference's node and name: {e}"),
        )
    })?;
    let full = format!("{node}/{name}");
    if snapshot
        .resources
        .iter()
        .any(|r| r.name == full && r.role == Role::Reference)
    {
        Ok(uri)
    } else {
        Err(refuse(
            StatusCode::NOT_FOUND,
            format!("no reference `{full}` is served"),
        ))
    }
}

async fn set_reference(
    State(console): State<Console>,
    Path((node, name)): Path<(String, String)>,
    bytes: Bytes,
) -> Answer {
    let ReferenceValue { value } = body(&bytes)?;
    let uri = served_reference(&snapshot(&console), &node, &name)?;
    let patch = json!({ "value": value });
    match console.node.call(&uri, Operation::Update { patch }).await {
        Ok(state) => ok(state),
        // The reference checks the value (its dimension, finiteness) and says why not.
        Err(e) => refused(StatusCode::UNPROCESSABLE_ENTITY, format!("{uri}: {e}")),
    }
}

async fn remove_reference(
    State(console): State<Console>,
    Path((node, name)): Path<(String, String)>,
) -> Answer {
    served_reference(&snapshot(&console), &node, &name)?;
    let manager = crate::live::manager_of(&node).map_err(|e| refuse(StatusCode::BAD_REQUEST, e))?;
    let patch = json!({ "remove_reference": name });
    match console
        .node
        .call(&manager, Operation::Update { patch })
        .await
    {
        Ok(_) => ok(json!({"removed": format!("{node}/{name}")})),
        Err(e) => refused(StatusCode::BAD_GATEWAY, format!("{manager}: {e}")),
    }
}
