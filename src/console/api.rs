//! The console's HTTP routes. Bodies are JSON; every refusal is a 4xx (or a 502 when the network
//! refused) with `{"error": "<why>"}`, and nothing the page sends can stop the server.
//!
//! - `GET /api/directory`: the [`Snapshot`].
//! - `POST /api/options` `{"potential", "feedback", "reference"}` (each optional): every entry of
//!   the four boxes, legal or not with the reason, given the choices made.
//! - `POST /api/law` `{"law": <law JSON or text>}`: the law as text, and whether it type-checks.
//! - `POST /api/laws` `{"name", "law"}`: starts the law through the law manager of its first
//!   controller's effector's node.
//! - `PUT /api/laws/{node}/{name}` `{"law"}`: swaps a running law's controllers (added, reordered,
//!   removed) between two cycles.
//! - `DELETE /api/laws/{node}/{name}`: stops a law; its effectors hold.
//! - `/api/references`: set-points (see `references`).
//! - `GET /api/events`: server-sent events, `directory` (a [`Snapshot`], at connection and at
//!   each change), `status` (`{"uri", "status", "samples"}`, a law's status), `learning`
//!   (`{"uri", "state"}`, a learning run's), `scene` (`{"uri", "time", "scene"}`, a robot's) and
//!   `sequence` (a sequence's progress, see `sequences`).

use std::collections::VecDeque;
use std::convert::Infallible;
use std::sync::Arc;

use axum::Router;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use cb_actors::contract::{Address, LawSource, ServiceKind};
use cb_actors::syntax;
use cb_runtime::node::Node;
use cb_runtime::wire::{Operation, Uri};
use cb_services::{BoundLaw, ControlLaw, ControllerSpec, PotentialKind, ResourceName, Role};
use serde::{Deserialize, Serialize};
use serde_json::json;
use tokio::sync::broadcast;

use super::directory::{Directory, Snapshot};

/// What the routes share.
#[derive(Clone, Debug)]
pub struct Console {
    pub node: Arc<Node>,
    pub directory: Directory,
    pub sequences: super::sequences::Running,
}

pub fn routes(console: Console) -> Router {
    Router::new()
        .route("/", get(|| asset("text/html; charset=utf-8", INDEX)))
        .route("/app.js", get(|| asset("text/javascript", APP_JS)))
        .route("/app.css", get(|| asset("text/css", APP_CSS)))
        .route(
            "/vendor/uPlot.iife.min.js",
            get(|| asset("text/javascript", UPLOT_JS)),
        )
        .route(
            "/vendor/uPlot.min.css",
            get(|| asset("text/css", UPLOT_CSS)),
        )
        .route("/api/directory", get(directory))
        .route("/api/options", post(options))
        .route("/api/law", post(check))
        .route("/api/laws", post(start))
        .route("/api/laws/{node}/{name}", put(replace).delete(stop))
        .route("/api/events", get(events))
        .merge(super::references::routes())
        .merge(super::schemas::routes())
        .merge(super::sequences::routes())
        .merge(super::world::routes())
        .fallback(|| async { refuse(StatusCode::NOT_FOUND, "no such page or route") })
        .layer(axum::middleware::from_fn(json_only))
        .with_state(console)
}

/// Refuses a `POST` or `PUT` that is not JSON. Besides saying so, this keeps other sites'
/// pages from acting through a browser on this machine: a cross-origin request can only be
/// JSON after a preflight, which this server never grants.
async fn json_only(request: axum::extract::Request, next: axum::middleware::Next) -> Response {
    let writes = matches!(
        *request.method(),
        axum::http::Method::POST | axum::http::Method::PUT
    );
    let json = request
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if writes && !json {
        return refuse(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "send JSON, with `content-type: application/json`",
        );
    }
    next.run(request).await
}

const INDEX: &str = include_str!("assets/index.html");
const APP_JS: &str = include_str!("assets/app.js");
const APP_CSS: &str = include_str!("assets/app.css");
const UPLOT_JS: &str = include_str!("assets/vendor/uplot/uPlot.iife.min.js");
const UPLOT_CSS: &str = include_str!("assets/vendor/uplot/uPlot.min.css");

async fn asset(content_type: &'static str, body: &'static str) -> Response {
    ([(header::CONTENT_TYPE, content_type)], body).into_response()
}

/// What a route answers: its response, or a refusal.
pub(super) type Answer = Result<Response, Response>;

/// A JSON answer.
pub(super) fn ok(value: impl Serialize) -> Answer {
    Ok(axum::Json(value).into_response())
}

/// A refusal, as an [`Answer`].
pub(super) fn refused<T>(status: StatusCode, why: impl std::fmt::Display) -> Result<T, Response> {
    Err(refuse(status, why))
}

/// A refusal: its status and `{"error": why}`.
pub(super) fn refuse(status: StatusCode, why: impl std::fmt::Display) -> Response {
    (status, axum::Json(json!({"error": why.to_string()}))).into_response()
}

/// A request body as `T`, or a 400 that says what is wrong with it.
pub(super) fn body<T: for<'de> Deserialize<'de>>(bytes: &Bytes) -> Result<T, Response> {
    serde_json::from_slice(bytes).map_err(|e| {
        refuse(
            StatusCode::BAD_REQUEST,
            format!("the request body is not what this route takes: {e}"),
        )
    })
}

pub(super) fn snapshot(console: &Console) -> Arc<Snapshot> {
    Arc::clone(&console.directory.snapshot.borrow())
}

async fn directory(State(console): State<Console>) -> Response {
    axum::Json(&*snapshot(&console)).into_response()
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Choice {
    potential: Option<String>,
    feedback: Option<String>,
    reference: Option<String>,
}

/// One entry of a box.
#[derive(Debug, Serialize)]
struct Item {
    name: String,
    #[serde(rename = "type")]
    ty: String,
    legal: bool,
    /// Why it cannot be chosen now.
    #[serde(skip_serializing_if = "Option::is_none")]
    reason: Option<String>,
}

/// The paper's four boxes, each entry legal or not given the choices made.
#[derive(Debug, Serialize)]
struct Boxes {
    /// Whether the chosen potential needs a reference (`null` before one is chosen).
    needs_reference: Option<bool>,
    /// Whether it may take one (the harmonic potential's goal is optional).
    takes_reference: Option<bool>,
    potentials: Vec<Item>,
    feedback: Vec<Item>,
    references: Vec<Item>,
    effectors: Vec<Item>,
}

async fn options(State(console): State<Console>, bytes: Bytes) -> Answer {
    let choice: Choice = match body(&bytes) {
        Ok(c) => c,
        Err(refusal) => return Err(refusal),
    };
    match boxes(&snapshot(&console), &choice) {
        Ok(b) => ok(b),
        Err(why) => refused(StatusCode::UNPROCESSABLE_ENTITY, why),
    }
}

/// Fills the boxes: an entry is legal when a controller of the choices made and it could
/// type-check; an illegal one carries the reason.
fn boxes(snapshot: &Snapshot, choice: &Choice) -> Result<Boxes, String> {
    let set = snapshot.resource_set();
    let potential = match &choice.potential {
        None => None,
        Some(p) => Some(snapshot.potential(p).ok_or_else(|| {
            format!(
                "`{p}` is not a potential served here; served: {}",
                snapshot.potentials.join(", ")
            )
        })?),
    };
    let find = |name: &Option<String>, role: &str| -> Result<_, String> {
        match name {
            None => Ok(None),
            Some(n) => snapshot
                .resources
                .iter()
                .find(|r| &r.name == n)
                .map(Some)
                .ok_or_else(|| format!("no {role} named `{n}` is served")),
        }
    };
    let feedback = find(&choice.feedback, "feedback sensor")?;
    let reference = find(&choice.reference, "reference")?;
    let item = |r: &super::directory::ResourceView, reason: Option<String>| Item {
        name: r.name.clone(),
        ty: r.ty.clone(),
        legal: reason.is_none(),
        reason,
    };
    let with_role = |role: Role| snapshot.resources.iter().filter(move |r| r.role == role);
    let potentials = snapshot
        .potentials
        .iter()
        .filter_map(|p| PotentialKind::ALL.into_iter().find(|k| k.name() == p))
        .map(|p| {
            let reason = set.fits(p).is_empty().then(|| {
                format!(
                    "no sensor served here fits it (it takes {})",
                    p.input_description()
                )
            });
            Item {
                name: p.name().to_string(),
                ty: p.input_description().to_string(),
                legal: reason.is_none(),
                reason,
            }
        })
        .collect();
    let feedback_box = with_role(Role::Feedback)
        .map(|r| {
            let reason = match potential {
                None => Some("choose a potential first".to_string()),
                Some(p) if !p.accepts(&r.signal) => Some(format!(
                    "{p} takes {}; this is {}",
                    p.input_description(),
                    r.ty
                )),
                Some(_) => None,
            };
            item(r, reason)
        })
        .collect();
    let references = with_role(Role::Reference)
        .map(|r| {
            let reason = match (potential, feedback) {
                (None, _) => Some("choose a potential first".to_string()),
                (Some(p), _) if !p.takes_reference() => Some(format!("{p} takes no reference")),
                (Some(_), None) => Some("choose a feedback sensor first".to_string()),
                (Some(_), Some(f)) if f.signal != r.signal => {
                    Some(format!("this is {}; the feedback is {}", r.ty, f.ty))
                }
                _ => None,
            };
            item(r, reason)
        })
        .collect();
    let effectors = with_role(Role::Effector)
        .map(|r| {
            let reason = match (potential, feedback) {
                (None, _) => Some("choose a potential first".to_string()),
                (Some(_), None) => Some("choose a feedback sensor first".to_string()),
                (Some(p), Some(f)) => {
                    let spec = ControllerSpec {
                        potential: p,
                        feedback: ResourceName::new(f.name.clone()).map_err(|e| e.to_string())?,
                        reference: reference
                            .map(|r| ResourceName::new(r.name.clone()))
                            .transpose()
                            .map_err(|e| e.to_string())?,
                        effector: ResourceName::new(r.name.clone()).map_err(|e| e.to_string())?,
                    };
                    match set.check(&spec) {
                        Ok(_) => None,
                        // A missing reference is the reference box's business.
                        Err(cb_services::resource::TypeError::MissingReference { .. }) => None,
                        // The first clause: the lists of what would fit are in the other boxes.
                        Err(e) => Some(first_clause(&e.to_string())),
                    }
                }
            };
            Ok(item(r, reason))
        })
        .collect::<Result<_, String>>()?;
    Ok(Boxes {
        needs_reference: potential.map(PotentialKind::needs_reference),
        takes_reference: potential.map(PotentialKind::takes_reference),
        potentials,
        feedback: feedback_box,
        references,
        effectors,
    })
}

fn first_clause(message: &str) -> String {
    message.split(';').next().unwrap_or(message).to_string()
}

/// A law from the page: JSON (`{"controllers": [...]}`) or text.
pub(super) fn parse_law(source: LawSource) -> Result<ControlLaw, String> {
    match source {
        LawSource::Json(law) => Ok(law),
        LawSource::Text(text) => syntax::parse(&text).map_err(|e| e.to_string()),
    }
}

/// `Ok` if `law` binds against what the network serves now, else why not.
pub(super) fn type_check(snapshot: &Snapshot, law: &ControlLaw) -> Result<(), String> {
    BoundLaw::bind(law.clone(), &snapshot.resource_set())
        .map(|_| ())
        .map_err(|e| e.to_string())
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LawBody {
    law: LawSource,
}

async fn check(State(console): State<Console>, bytes: Bytes) -> Answer {
    let LawBody { law } = body(&bytes)?;
    let law = parse_law(law).map_err(|why| refuse(StatusCode::UNPROCESSABLE_ENTITY, why))?;
    let error = if law.controllers.is_empty() {
        None
    } else {
        type_check(&snapshot(&console), &law).err()
    };
    ok(json!({"text": syntax::print(&law), "law": law, "error": error}))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StartBody {
    name: String,
    law: LawSource,
}

async fn start(State(console): State<Console>, bytes: Bytes) -> Answer {
    let StartBody { name, law } = body(&bytes)?;
    let law = parse_law(law).map_err(|why| refuse(StatusCode::UNPROCESSABLE_ENTITY, why))?;
    let snapshot = snapshot(&console);
    if let Err(why) = type_check(&snapshot, &law) {
        return refused(StatusCode::UNPROCESSABLE_ENTITY, why);
    }
    let Some(first) = law.controllers.first() else {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            "the law has no controller",
        );
    };
    let on = match Address::parse(&first.controller.effector) {
        Ok(a) => a.node().to_string(),
        Err(e) => return refused(StatusCode::UNPROCESSABLE_ENTITY, e),
    };
    if !snapshot.managers.contains(&on) {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("node `{on}` serves no law manager to start the law on"),
        );
    }
    if Uri::new(&on, ServiceKind::Law.as_str(), &name).is_err() {
        return refused(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!(
                "`{name}` is not a law name: 1 to 64 letters, digits, `_`, `-` or `.`, no spaces"
            ),
        );
    }
    let uri = format!("cb/{on}/law/{name}");
    if snapshot.laws.contains(&uri) {
        return refused(
            StatusCode::CONFLICT,
            format!("a law named `{name}` already runs on `{on}`: stop it or choose another name"),
        );
    }
    let law_uri = Uri::parse(&uri).map_err(|e| refuse(StatusCode::UNPROCESSABLE_ENTITY, e))?;
    // Followed from before its first cycle, so the page sees its potentials from the start.
    console
        .directory
        .follow_from_start(&console.node, &law_uri)
        .await;
    match crate::live::start_managed(&console.node, &on, &name, &law).await {
        Ok(status) => ok(json!({"uri": uri, "status": status})),
        Err(e) => {
            console.directory.forget(&law_uri);
            refused(StatusCode::BAD_GATEWAY, format!("{e:#}"))
        }
    }
}

/// The URI of the law `node`/`name`, if it is running.
fn running(snapshot: &Snapshot, node: &str, name: &str) -> Result<Uri, Response> {
    let uri = Uri::new(node, ServiceKind::Law.as_str(), name).map_err(|e| {
        refuse(
            StatusCode::BAD_REQUEST,
            format!("not a law's node and name: {e}"),
        )
    })?;
    if snapshot.laws.contains(&uri.to_string()) {
        Ok(uri)
    } else {
        Err(refuse(
            StatusCode::NOT_FOUND,
            format!("no law `{name}` runs on `{node}`"),
        ))
    }
}

async fn replace(
    State(console): State<Console>,
    Path((node, name)): Path<(String, String)>,
    bytes: Bytes,
) -> Answer {
    let LawBody { law } = body(&bytes)?;
    let law = parse_law(law).map_err(|why| refuse(StatusCode::UNPROCESSABLE_ENTITY, why))?;
    let snapshot = snapshot(&console);
    let uri = running(&snapshot, &node, &name)?;
    if let Err(why) = type_check(&snapshot, &law) {
        return refused(StatusCode::UNPROCESSABLE_ENTITY, why);
    }
    let state = json!({ "law": law });
    match console.node.call(&uri, Operation::Replace { state }).await {
        Ok(_) => ok(json!({"uri": uri.to_string(), "text": syntax::print(&law)})),
        Err(e) => refused(StatusCode::BAD_GATEWAY, format!("{uri}: {e}")),
    }
}

async fn stop(
    State(console): State<Console>,
    Path((node, name)): Path<(String, String)>,
) -> Answer {
    let snapshot = snapshot(&console);
    let uri = running(&snapshot, &node, &name)?;
    // Through the manager when it runs the law (it then forgets it), else at the law's URI
    // (a law `cb run` serves), as `cb stop` does.
    let managed = match crate::live::manager_of(&node) {
        Ok(manager) => match console.node.call(&manager, Operation::Get).await {
            Ok(listing) => serde_json::from_value::<cb_actors::manager::ManagerState>(listing)
                .is_ok_and(|l| l.laws.contains_key(&name))
                .then_some(manager),
            Err(_) => None,
        },
        Err(_) => None,
    };
    let result = match managed {
        Some(manager) => {
            let patch = json!({ "stop": name });
            console
                .node
                .call(&manager, Operation::Update { patch })
                .await
        }
        None => console.node.call(&uri, Operation::Drop).await,
    };
    match result {
        Ok(_) => ok(json!({"stopped": uri.to_string()})),
        Err(e) => refused(StatusCode::BAD_GATEWAY, format!("cannot stop {uri}: {e}")),
    }
}

/// The event stream's state: the directory watched, the statuses subscribed to, and the events
/// ready to go.
struct Events {
    snapshot: tokio::sync::watch::Receiver<Arc<Snapshot>>,
    statuses: broadcast::Receiver<(&'static str, Arc<str>)>,
    ready: VecDeque<Event>,
}

async fn events(State(console): State<Console>) -> Response {
    let mut snapshot = console.directory.snapshot.clone();
    let first = Arc::clone(&snapshot.borrow_and_update());
    let mut ready = VecDeque::from([directory_event(&first)]);
    // Subscribe before reading the latest statuses, so none falls between the two.
    let statuses = console.directory.statuses.subscribe();
    for status in console
        .directory
        .latest
        .lock()
        .expect("not poisoned")
        .values()
    {
        ready.push_back(Event::default().event("status").data(&**status));
    }
    let state = Events {
        snapshot,
        statuses,
        ready,
    };
    let stream = futures_util::stream::unfold(state, |mut s| async move {
        loop {
            if let Some(event) = s.ready.pop_front() {
                return Some((Ok::<_, Infallible>(event), s));
            }
            tokio::select! {
                changed = s.snapshot.changed() => {
                    changed.ok()?;
                    let now = Arc::clone(&s.snapshot.borrow_and_update());
                    s.ready.push_back(directory_event(&now));
                }
                status = s.statuses.recv() => match status {
                    Ok((name, text)) => s.ready.push_back(Event::default().event(name).data(&*text)),
                    // A page too slow for every status skips to the next ones.
                    Err(broadcast::error::RecvError::Lagged(_)) => {}
                    Err(broadcast::error::RecvError::Closed) => return None,
                },
            }
        }
    });
    Sse::new(stream)
        .keep_alive(KeepAlive::default())
        .into_response()
}

fn directory_event(snapshot: &Snapshot) -> Event {
    Event::default()
        .event("directory")
        .data(serde_json::to_string(snapshot).unwrap_or_else(|_| "{}".into()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::console::directory::ResourceView;
    use cb_services::SignalType;

    fn view(name: &str, role: Role, signal: SignalType, maps: &[&str]) -> ResourceView {
        ResourceView {
            name: name.into(),
            role,
            ty: signal.to_string(),
            maps: maps.iter().map(|m| m.to_string()).collect(),
            signal,
        }
    }

    fn dexterish() -> Snapshot {
        let arm = SignalType::configuration("arm", 7);
        let head = SignalType::configuration("pan_tilt", 2);
        Snapshot {
            resources: vec![
                view("r/arm", Role::Effector, arm.clone(), &[]),
                view("r/head", Role::Effector, head.clone(), &[]),
                view("r/arm.joints", Role::Feedback, arm, &[]),
                view(
                    "r/hand.position",
                    Role::Feedback,
                    SignalType::Position,
                    &["r/arm"],
                ),
                view("r/ball", Role::Reference, SignalType::Position, &[]),
                view("r/look", Role::Reference, head, &[]),
            ],
            potentials: vec!["hooke".into(), "joint_centring".into()],
            managers: vec!["r".into()],
            laws: vec![],
            stores: vec![],
            learners: vec![],
            robots: vec![],
            error: None,
        }
    }

    fn legal(items: &[Item]) -> Vec<&str> {
        items
            .iter()
            .filter(|i| i.legal)
            .map(|i| i.name.as_str())
            .collect()
    }

    #[test]
    fn the_boxes_offer_only_what_type_checks_with_the_choices_made() {
        let s = dexterish();
        let none = boxes(&s, &Choice::default()).unwrap();
        assert_eq!(legal(&none.potentials), ["hooke", "joint_centring"]);
        assert!(legal(&none.feedback).is_empty());
        assert_eq!(
            none.feedback[0].reason.as_deref(),
            Some("choose a potential first")
        );
        let hooke = Choice {
            potential: Some("hooke".into()),
            feedback: Some("r/hand.position".into()),
            reference: Some("r/ball".into()),
        };
        let b = boxes(&s, &hooke).unwrap();
        assert_eq!(legal(&b.feedback), ["r/arm.joints", "r/hand.position"]);
        assert_eq!(legal(&b.references), ["r/ball"]);
        let look = b.references.iter().find(|i| i.name == "r/look").unwrap();
        assert!(
            look.reason
                .as_deref()
                .unwrap()
                .contains("the feedback is position"),
            "{look:?}"
        );
        assert_eq!(legal(&b.effectors), ["r/arm"]);
        let head = b.effectors.iter().find(|i| i.name == "r/head").unwrap();
        let reason = head.reason.as_deref().unwrap();
        assert!(reason.contains("neither matches feedback"), "{reason}");
        assert!(!reason.contains(';'), "{reason}");
        let centring = Choice {
            potential: Some("joint_centring".into()),
            feedback: Some("r/arm.joints".into()),
            reference: None,
        };
        let b = boxes(&s, &centring).unwrap();
        assert_eq!(legal(&b.feedback), ["r/arm.joints"]);
        assert!(legal(&b.references).is_empty());
        assert_eq!(
            b.references[0].reason.as_deref(),
            Some("joint_centring takes no reference")
        );
        assert_eq!(legal(&b.effectors), ["r/arm"]);
    }

    #[test]
    fn choices_that_name_nothing_served_are_refused_with_what_is() {
        let s = dexterish();
        let bad = Choice {
            potential: Some("gravity".into()),
            ..Choice::default()
        };
        let err = boxes(&s, &bad).unwrap_err();
        assert!(err.contains("served: hooke, joint_centring"), "{err}");
        let bad = Choice {
            potential: Some("hooke".into()),
            feedback: Some("r/nothing".into()),
            reference: None,
        };
        assert!(boxes(&s, &bad).unwrap_err().contains("`r/nothing`"));
    }

    #[test]
    fn a_law_is_checked_against_what_is_served() {
        let s = dexterish();
        let good = parse_law(LawSource::Text(
            "joint_centring(r/arm.joints, r/arm) <| hooke(r/hand.position, r/ball, r/arm)".into(),
        ))
        .unwrap();
        assert_eq!(type_check(&s, &good), Ok(()));
        let bad = parse_law(LawSource::Text(
            "hooke(r/hand.position, r/ball, r/head)".into(),
        ))
        .unwrap();
        let err = type_check(&s, &bad).unwrap_err();
        assert!(err.contains("r/head"), "{err}");
        assert!(parse_law(LawSource::Text("hooke(".into())).is_err());
    }
}
