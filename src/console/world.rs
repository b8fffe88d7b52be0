//! The console's changes to a robot's world, through its robot service (`docs/PROTOCOL.md`,
//! the robot service's `update`).
//!
//! - `PUT /api/robots/{node}/{robot}/bodies/{body}` `{"position": [x, y, z]}`: moves a body of
//!   the robot's world (an obstacle or an object) there, turned as it was.

use axum::Router;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::routing::put;
use cb_actors::contract::ServiceKind;
use cb_runtime::wire::{Operation, Uri};
use serde::Deserialize;
use serde_json::json;

use super::api::{Answer, Console, body, ok, refuse, refused, snapshot};

pub fn routes() -> Router<Console> {
    Router::new().route("/api/robots/{node}/{robot}/bodies/{body}", put(move_body))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Place {
    position: Vec<f64>,
}

async fn move_body(
    State(console): State<Console>,
    Path((node, robot, name)): Path<(String, String, String)>,
    bytes: Bytes,
) -> Answer {
    let Place { position } = body(&bytes)?;
    let uri = Uri::new(&node, ServiceKind::Robot.as_str(), &robot).map_err(|e| {
        refuse(
            StatusCode::BAD_REQUEST,
            format!("not a robot's node and name: {e}"),
        )
    })?;
    if !snapshot(&console).robots.contains(&uri.to_string()) {
        return refused(
            StatusCode::NOT_FOUND,
            format!("no robot `{node}/{robot}` is served"),
        );
    }
    let patch = json!({"move": {"body": name, "position": position}});
    match console.node.call(&uri, Operation::Update { patch }).await {
        Ok(_) => ok(json!({"moved": name, "position": position})),
        // The robot checks the body and the position and says why not.
        Err(e) => refused(StatusCode::UNPROCESSABLE_ENTITY, format!("{uri}: {e}")),
    }
}
