//! The console's sequences (the paper's sequence tab): control laws run one after another, each
//! started through the law manager of its effector's node as `<name>.<k>`, watched until it is
//! quiescent, loses its superior controller's stimulus or runs out of time, then stopped (its
//! effectors hold) and the next started; a law that fails or does not bind ends the sequence,
//! as `cb seq` does.
//!
//! - `POST /api/sequences` `{"name", "laws": [<law JSON or text>, ...], "step_limit"}`: starts one.
//! - `DELETE /api/sequences/{name}`: stops it (the law running stops, its effectors hold).
//!
//! Its progress comes as `sequence` events on `/api/events`: `{"name", "laws": [text...],
//! "steps": [{"law": uri, "outcome": "quiescent" | "lost" | "timed out" | "failed" | null,
//! "state", "time"}], "phase": "running" | "done" | "failed" | "stopped", "error"}`.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::Router;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::routing::{delete, post};
use cb_actors::contract::{Address, LawPhase, LawSource, LawStatus, ServiceKind};
use cb_actors::syntax;
use cb_runtime::wire::{Operation, Uri};
use cb_services::ControlLaw;
use serde::{Deserialize, Serialize};
use serde_json::json;

use super::api::{Answer, Console, body, ok, parse_law, refused, snapshot, type_check};

/// The sequences the console runs, by name: the task that runs each.
pub type Running = Arc<Mutex<BTreeMap<String, tokio::task::JoinHandle<()>>>>;

pub fn routes() -> Router<Console> {
    Router::new()
        .route("/api/sequences", post(start))
        .route("/api/sequences/{name}", delete(stop))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Start {
    name: String,
    laws: Vec<LawSource>,
    /// Wall seconds a step may take before the sequence moves on.
    #[serde(default = "default_limit")]
    step_limit: f64,
}

fn default_limit() -> f64 {
    30.0
}

/// One step's progress, as the page shows it.
#[derive(Clone, Debug, Default, Serialize)]
struct Step {
    law: String,
    outcome: Option<&'static str>,
    state: Option<String>,
    time: Option<f64>,
}

/// A sequence's progress.
#[derive(Clone, Debug, Serialize)]
struct Progress {
    name: String,
    laws: Vec<String>,
    steps: Vec<Step>,
    phase: &'static str,
    error: Option<String>,
}

async fn start(State(console): State<Console>, bytes: Bytes) -> Answer {
    let Start {
        name,
        laws,
        step_limit,
    } = body(&bytes)?;
    if !(step_limit > 0.0 && step_limit <= 3600.0) {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            "the step limit is seconds above zero, an hour at most",
        );
    }
    if laws.is_empty() {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            "a sequence needs at least one law",
        );
    }
    if cb_runtime::wire::Segment::new(format!("{name}.{}", laws.len())).is_err() {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("`{name}` is not a sequence name: letters, digits, `_`, `-` or `.`, no spaces"),
        );
    }
    // Every law is checked before the first starts.
    let snap = snapshot(&console);
    let mut parsed = Vec::with_capacity(laws.len());
    for (k, law) in laws.into_iter().enumerate() {
        let law = match parse_law(law) {
            Ok(l) => l,
            Err(why) => {
                return refused(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    format!("law {}: {why}", k + 1),
                );
            }
        };
        if let Err(why) = type_check(&snap, &law) {
            return refused(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("law {}: {why}", k + 1),
            );
        }
        let node = match law
            .controllers
            .first()
            .map(|c| Address::parse(&c.controller.effector))
        {
            Some(Ok(a)) => a.node().to_string(),
            _ => {
                return refused(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    format!("law {}: no effector", k + 1),
                );
            }
        };
        if !snap.managers.contains(&node) {
            return refused(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("law {}: node `{node}` serves no law manager", k + 1),
            );
        }
        parsed.push((node, law));
    }
    let mut running = console.sequences.lock().expect("not poisoned");
    if running.get(&name).is_some_and(|t| !t.is_finished()) {
        return refused(
            StatusCode::CONFLICT,
            format!("a sequence named `{name}` is running: stop it or choose another name"),
        );
    }
    let progress = Progress {
        name: name.clone(),
        laws: parsed.iter().map(|(_, l)| syntax::print(l)).collect(),
        steps: Vec::new(),
        phase: "running",
        error: None,
    };
    let task = tokio::spawn(run(
        console.clone(),
        parsed,
        Duration::from_secs_f64(step_limit),
        progress.clone(),
    ));
    running.insert(name, task);
    ok(progress)
}

fn publish(console: &Console, progress: &Progress) {
    let text: Arc<str> = serde_json::to_string(progress)
        .unwrap_or_else(|_| "{}".into())
        .into();
    let _ = console.directory.statuses.send(("sequence", text));
}

/// Runs the steps in order (see the module documentation).
async fn run(
    console: Console,
    laws: Vec<(String, ControlLaw)>,
    limit: Duration,
    mut progress: Progress,
) {
    publish(&console, &progress);
    for (k, (node, law)) in laws.into_iter().enumerate() {
        let name = format!("{}.{}", progress.name, k + 1);
        let uri = match Uri::new(&node, ServiceKind::Law.as_str(), &name) {
            Ok(u) => u,
            Err(e) => return fail(&console, &mut progress, e.to_string()),
        };
        progress.steps.push(Step {
            law: uri.to_string(),
            ..Step::default()
        });
        publish(&console, &progress);
        let statuses = match console.node.subscribe(&uri).await {
            Ok(s) => s,
            Err(e) => return fail(&console, &mut progress, e.to_string()),
        };
        console
            .directory
            .follow_from_start(&console.node, &uri)
            .await;
        if let Err(e) = crate::live::start_managed(&console.node, &node, &name, &law).await {
            console.directory.forget(&uri);
            return fail(&console, &mut progress, format!("step {}: {e:#}", k + 1));
        }
        let deadline = tokio::time::Instant::now() + limit;
        let mut last: Option<LawStatus> = None;
        let outcome = loop {
            let next = tokio::time::timeout_at(deadline, statuses.next()).await;
            let Ok(Some(note)) = next else {
                break if next.is_err() { "timed out" } else { "failed" };
            };
            let Ok(status) = serde_json::from_value::<LawStatus>(note.state) else {
                continue;
            };
            let phase = status.phase;
            last = Some(status);
            match phase {
                LawPhase::Quiescent => break "quiescent",
                LawPhase::Lost => break "lost",
                LawPhase::Failed | LawPhase::Stopped => break "failed",
                LawPhase::Starting | LawPhase::Running => {}
            }
        };
        stop_law(&console, &node, &name).await;
        let step = progress.steps.last_mut().expect("pushed above");
        step.outcome = Some(outcome);
        step.state = last.as_ref().map(|s| s.state.to_string());
        step.time = last.as_ref().map(|s| s.time);
        if outcome == "failed" {
            let why = last
                .and_then(|s| s.error)
                .unwrap_or_else(|| "the law ended".into());
            return fail(&console, &mut progress, format!("step {}: {why}", k + 1));
        }
        publish(&console, &progress);
    }
    progress.phase = "done";
    publish(&console, &progress);
}

fn fail(console: &Console, progress: &mut Progress, error: String) {
    progress.phase = "failed";
    progress.error = Some(error);
    publish(console, progress);
}

async fn stop_law(console: &Console, node: &str, name: &str) {
    if let Ok(manager) = crate::live::manager_of(node) {
        let patch = json!({ "stop": name });
        if let Err(e) = console
            .node
            .call(&manager, Operation::Update { patch })
            .await
        {
            eprintln!("cannot stop {name} through {manager}: {e}");
        }
    }
}

async fn stop(State(console): State<Console>, Path(name): Path<String>) -> Answer {
    let task = console
        .sequences
        .lock()
        .expect("not poisoned")
        .remove(&name);
    let Some(task) = task.filter(|t| !t.is_finished()) else {
        return refused(
            StatusCode::NOT_FOUND,
            format!("no sequence `{name}` is running"),
        );
    };
    task.abort();
    // The step running when it was stopped: its law stops too, and its effectors hold.
    for uri in &snapshot(&console).laws {
        if let Ok(u) = Uri::parse(uri)
            && let Some(k) = u.name.as_str().strip_prefix(&format!("{name}."))
            && k.parse::<usize>().is_ok()
        {
            stop_law(&console, u.node.as_str(), u.name.as_str()).await;
        }
    }
    let text: Arc<str> = json!({"name": name, "phase": "stopped"}).to_string().into();
    let _ = console.directory.statuses.send(("sequence", text));
    ok(json!({"stopped": name}))
}
