//! The law supervisor over services: laws changed while they run, one-for-one restarts with a
//! limit, failure when nothing is left, clean stops. The robot is a two-joint point in the plane
//! served on one node; the test steps it between cycles (lockstep) and publishes its frame, so
//! runs are deterministic.
//!
//! Hermetic: one node on a unix socket, multicast scouting off, every await under a timeout.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use cb_actors::contract::{EffectorStatus, LawPhase, LawStatus, Range, ServiceKind};
use cb_actors::law::faults;
use cb_actors::manager::ManagerState;
use cb_actors::robot::CommandError;
use cb_actors::{Law, LawConfig, LawManager, Robot, Sensed, serve_reference, serve_robot, syntax};
use cb_runtime::node::{JsonService, Node, NodeConfig, NodeError};
use cb_runtime::wire::{Contract, ErrorCode, Operation, Uri};
use cb_services::math::{DMatrix, Vector3};
use cb_services::{Resource, ResourceName, ResourceSet, Role, Signal, SignalType};
use cb_testkit::{block_on, socket};
use serde_json::json;
use tokio::time::timeout;

const LIMIT: Duration = Duration::from_secs(20);

/// A point driven by two prismatic joints: its position is `(q0, q1, 0)`.
struct Point {
    q: [f64; 2],
    target: [f64; 2],
    time: f64,
}

fn name(s: &str) -> ResourceName {
    ResourceName::new(s).unwrap()
}

impl Point {
    fn step(&mut self) {
        self.q = self.target;
        self.time += 0.01;
    }
}

impl Robot for Point {
    fn resources(&self) -> ResourceSet {
        let mut set = ResourceSet::new();
        let config = SignalType::configuration("point", 2);
        set.add(Resource::new(name("xy"), Role::Effector, config.clone()))
            .unwrap();
        set.add(Resource::new(name("xy.joints"), Role::Feedback, config))
            .unwrap();
        set.add(Resource::new(
            name("tip"),
            Role::Feedback,
            SignalType::Position,
        ))
        .unwrap();
        set.declare_jacobian(&name("tip"), &name("xy")).unwrap();
        set
    }
    fn time(&self) -> f64 {
        self.time
    }
    fn sense(&self, sensor: &ResourceName) -> Option<Sensed> {
        match sensor.as_str() {
            "xy.joints" => Some(Sensed {
                value: Signal::new(SignalType::configuration("point", 2), self.q).ok(),
                jacobians: Vec::new(),
            }),
            "tip" => Some(Sensed {
                value: Signal::position(&Vector3::new(self.q[0], self.q[1], 0.0)).ok(),
                jacobians: vec![(
                    name("xy"),
                    DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]),
                )],
            }),
            _ => None,
        }
    }
    fn effector(&self, n: &ResourceName) -> Option<EffectorStatus> {
        (n.as_str() == "xy").then(|| EffectorStatus {
            ty: SignalType::configuration("point", 2),
            position: self.q.to_vec(),
            ranges: vec![
                Range {
                    lower: Some(-1.0),
                    upper: Some(1.0)
                };
                2
            ],
            target: self.target.to_vec(),
            holding: false,
            watchdog: 1.0,
            time: self.time,
        })
    }
    fn command(&mut self, _: &ResourceName, position: &[f64]) -> Result<(), CommandError> {
        self.target = [position[0], position[1]];
        Ok(())
    }
}

struct Rig {
    node: Arc<Node>,
    robot: Arc<Mutex<Point>>,
    _handles: Vec<cb_runtime::node::ServiceHandle>,
    services: cb_actors::RobotServices,
}

fn rig(tag: &str) -> Rig {
    let link = socket(&format!("sup-{tag}"));
    let node = Arc::new(Node::start(&NodeConfig::new("p", &[&link], &[])).unwrap());
    let robot = Arc::new(Mutex::new(Point {
        q: [0.0, 0.0],
        target: [0.0, 0.0],
        time: 0.0,
    }));
    let services = serve_robot(&node, "point", &robot).unwrap();
    let goal = |x: f64, y: f64| Signal::position(&Vector3::new(x, y, 0.0)).unwrap();
    let centre = Signal::new(SignalType::configuration("point", 2), [0.0, 0.0]).unwrap();
    let mut handles = vec![
        serve_reference(&node, "a", goal(0.5, 0.2)).unwrap(),
        serve_reference(&node, "b", goal(-0.3, 0.4)).unwrap(),
        serve_reference(&node, "c", goal(0.1, -0.6)).unwrap(),
        serve_reference(&node, "home", centre).unwrap(),
    ];
    // A sensor that breaks its contract: a position with one value.
    let broken = JsonService::new(
        Contract {
            name: "cb.sensor".into(),
            version: 1,
        },
        "position",
        json!({"type": {"kind": "position"}, "value": [1.0], "time": null, "maps": ["xy"]}),
        |_| Ok(()),
    );
    handles.push(
        node.serve(ServiceKind::Sensor.as_str(), "broken", broken)
            .unwrap(),
    );
    Rig {
        node,
        robot,
        _handles: handles,
        services,
    }
}

/// Steps the robot between statuses until `done` holds for one.
async fn until(rig: &Rig, law: &mut Law, done: impl Fn(&LawStatus) -> bool) -> LawStatus {
    timeout(LIMIT, async {
        loop {
            rig.robot.lock().unwrap().step();
            rig.services.feed().publish();
            let s = law.next_status().await.expect("the law runs");
            if done(&s) {
                return s;
            }
        }
    })
    .await
    .expect("in time")
}

fn tip(rig: &Rig) -> [f64; 2] {
    rig.robot.lock().unwrap().q
}

/// Whether the point is within a millimetre of `(x, y)`.
fn near(rig: &Rig, x: f64, y: f64) -> bool {
    let q = tip(rig);
    (q[0] - x).abs() < 1e-3 && (q[1] - y).abs() < 1e-3
}

/// Waits until the law's task has ended.
async fn finished(law: &Law) {
    timeout(LIMIT, async {
        while !law.is_finished() {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .expect("the law's task ends");
}

/// The controller of priority `priority` in `text`.
fn controller(text: &str, priority: usize) -> cb_services::ControllerSpec {
    syntax::parse(text).unwrap().controllers[priority]
        .controller
        .clone()
}

/// Starts `text` as the law `name` with the default settings.
async fn start(rig: &Rig, name: &str, text: &str) -> Law {
    start_with(rig, name, text, LawConfig::default()).await
}

/// Starts `text` as the law `name` with `config`.
async fn start_with(rig: &Rig, name: &str, text: &str, config: LawConfig) -> Law {
    let law = syntax::parse(text).unwrap();
    Law::start(Arc::clone(&rig.node), name, law, config)
        .await
        .unwrap()
}

const TO_A: &str = "hooke(p/tip, p/a, p/xy)";
const TO_B: &str = "hooke(p/tip, p/b, p/xy)";

#[test]
fn a_running_law_takes_new_controllers_reorders_and_drops_them() {
    block_on(async {
        let rig = rig("rebind");
        let config = LawConfig::default();
        let mut law = start_with(&rig, "l", TO_A, config).await;
        until(&rig, &mut law, |s| s.phase == LawPhase::Quiescent).await;
        let q = tip(&rig);
        assert!(
            (q[0] - 0.5).abs() < 1e-3 && (q[1] - 0.2).abs() < 1e-3,
            "{q:?}"
        );
        // Add a superior controller toward b: the law now goes to b, with a subject-to it.
        let text = format!("{TO_A} <| {TO_B}");
        law.set_law(syntax::parse(&text).unwrap()).await.unwrap();
        let s = until(&rig, &mut law, |s| {
            s.phase == LawPhase::Quiescent && s.controllers.len() == 2
        })
        .await;
        assert_eq!(s.text, text);
        let q = tip(&rig);
        assert!(
            (q[0] + 0.3).abs() < 1e-3 && (q[1] - 0.4).abs() < 1e-3,
            "{q:?}"
        );
        // Reorder: a superior again.
        law.set_law(syntax::parse(&format!("{TO_B} <| {TO_A}")).unwrap())
            .await
            .unwrap();
        // The controllers keep their phidot history, so the law reads quiescent until it moves.
        until(&rig, &mut law, |s| s.phase == LawPhase::Running).await;
        until(&rig, &mut law, |s| {
            s.phase == LawPhase::Quiescent
                && s.controllers[0]
                    .controller
                    .reference
                    .as_ref()
                    .unwrap()
                    .as_str()
                    == "p/a"
        })
        .await;
        let q = tip(&rig);
        assert!((q[0] - 0.5).abs() < 1e-3, "{q:?}");
        // Drop one; a law that does not bind is refused and the old one keeps running.
        law.set_law(syntax::parse("joint_centring(p/xy.joints, p/xy)").unwrap())
            .await
            .unwrap();
        until(&rig, &mut law, |s| {
            s.phase == LawPhase::Quiescent && s.controllers.len() == 1
        })
        .await;
        let err = law
            .set_law(syntax::parse("hooke(p/tip, p/home, p/xy)").unwrap())
            .await
            .unwrap_err();
        assert!(
            matches!(err, cb_actors::law::SetLawError::Bind(_)),
            "a law that does not bind is refused: {err}"
        );
        assert!(err.to_string().contains("configuration(point, 2)"), "{err}");
        let s = until(&rig, &mut law, |_| true).await;
        assert_eq!(s.text, "joint_centring(p/xy.joints, p/xy)");
        // Issue 12: the same swap asked by a client with `replace` is taken (it parses), and
        // the reason it does not bind stays in `error` while the old law cycles on.
        let swap = Operation::Replace {
            state: json!({"law": "hooke(p/tip, p/home, p/xy)"}),
        };
        timeout(LIMIT, rig.node.call(law.uri(), swap))
            .await
            .unwrap()
            .unwrap();
        let refused = until(&rig, &mut law, |s| s.error.is_some()).await;
        let cycle = refused.cycle;
        let later = until(&rig, &mut law, |s| s.cycle > cycle + 5).await;
        assert_eq!(later.text, "joint_centring(p/xy.joints, p/xy)");
        let error = later.error.expect("the refusal is still reported");
        assert!(error.contains("configuration(point, 2)"), "{error}");
        // A later swap that binds clears it.
        law.set_law(syntax::parse(TO_A).unwrap()).await.unwrap();
        let s = until(&rig, &mut law, |s| {
            s.controllers.len() == 1 && s.error.is_none()
        })
        .await;
        assert_eq!(s.text, TO_A);
        law.stop().await;
    });
}

/// The supervisor is an actor that waits for frames between its turns without holding its
/// messages back: a lockstep law (no staleness limit) whose robot has stopped stepping still
/// takes a swap and a stop at once.
#[test]
fn a_law_waiting_for_a_frame_that_never_comes_still_swaps_and_stops() {
    block_on(async {
        let rig = rig("waiting");
        let config = LawConfig {
            stale_after: None,
            ..LawConfig::default()
        };
        let mut law = start_with(&rig, "l", TO_A, config).await;
        until(&rig, &mut law, |s| s.cycle >= 1).await;
        // No more frames from here on.
        let swap = law.set_law(syntax::parse(TO_B).unwrap());
        timeout(LIMIT, swap)
            .await
            .expect("swapped without a frame")
            .unwrap();
        let s = timeout(LIMIT, law.next_status()).await.unwrap().unwrap();
        assert_eq!(s.text, TO_B);
        assert_eq!(s.phase, LawPhase::Starting, "bound, not yet cycled: {s:?}");
        let uri = law.uri().clone();
        timeout(LIMIT, law.stop())
            .await
            .expect("stopped without a frame");
        let gone = timeout(LIMIT, rig.node.call(&uri, Operation::Get))
            .await
            .unwrap();
        assert!(gone.is_err(), "the law's service is withdrawn: {gone:?}");
    });
}

#[test]
fn a_failing_controller_is_restarted_then_removed_one_for_one() {
    block_on(async {
        let rig = rig("restart");
        let config = LawConfig {
            max_restarts: 2,
            ..LawConfig::default()
        };
        let text = format!("hooke(p/broken, p/b, p/xy) <| {TO_A}");
        let mut law = start_with(&rig, "l", &text, config).await;
        let s = until(&rig, &mut law, |s| !s.removed.is_empty()).await;
        assert!(
            s.removed[0].contains("p/broken") && s.removed[0].contains("3 values, got 1"),
            "{:?}",
            s.removed
        );
        assert_eq!(s.law.controllers.len(), 1, "the healthy controller stays");
        let s = until(&rig, &mut law, |s| s.phase == LawPhase::Quiescent).await;
        assert_eq!(s.text, TO_A);
        let q = tip(&rig);
        assert!((q[0] - 0.5).abs() < 1e-3, "{q:?}");
        law.stop().await;
    });
}

#[test]
fn a_law_whose_every_controller_fails_stops_as_failed() {
    block_on(async {
        let rig = rig("fail");
        let config = LawConfig {
            max_restarts: 1,
            ..LawConfig::default()
        };
        let law = syntax::parse("hooke(p/broken, p/b, p/xy)").unwrap();
        let mut law = Law::start(Arc::clone(&rig.node), "l", law, config)
            .await
            .unwrap();
        let s = until(&rig, &mut law, |s| s.phase == LawPhase::Failed).await;
        assert_eq!(s.removed.len(), 1);
        finished(&law).await;
    });
}

/// Issue 17: a controller that panics in its actor is restarted by its supervisor (the arbiter
/// and every other actor on it survive), and the law goes on to converge.
#[test]
fn a_panicking_controller_is_restarted_by_its_supervisor() {
    block_on(async {
        let rig = rig("panic");
        let config = LawConfig {
            max_restarts: 3,
            ..LawConfig::default()
        };
        // Faults are process-wide: no other test here runs this controller (or the next test's).
        let text = "hooke(p/xy.joints, p/home, p/xy) <| hooke(p/tip, p/a, p/xy)";
        let armed = controller(text, 1);
        let mut law = start_with(&rig, "l", text, config).await;
        until(&rig, &mut law, |s| s.cycle >= 2).await;
        faults::panic_controller(&armed, 2);
        // `a <| b`: b is superior (priority 0), the centring toward home is priority 1.
        let s = until(&rig, &mut law, |s| s.restarts.get(1) == Some(&2)).await;
        assert_eq!(
            s.restarts[0], 0,
            "only the panicking controller restarts: {s:?}"
        );
        assert!(s.removed.is_empty(), "{:?}", s.removed);
        let error = s.error.expect("the cycle's failure is reported");
        assert!(
            error.contains("the controller panicked: a fault armed"),
            "{error}"
        );
        let s = until(&rig, &mut law, |s| s.phase == LawPhase::Quiescent).await;
        assert_eq!(s.law.controllers.len(), 2, "both controllers stay: {s:?}");
        assert!(near(&rig, 0.5, 0.2), "{:?}", tip(&rig));
        // The node's other actors still answer.
        timeout(LIMIT, rig.node.call(law.uri(), Operation::Get))
            .await
            .unwrap()
            .unwrap();
        law.stop().await;
    });
}

/// Issue 17: a law whose every controller panics past its restart limit stops as failed, sends
/// no command after, and its effector holds where it was.
#[test]
fn a_law_past_its_restart_limit_stops_with_its_effector_holding() {
    block_on(async {
        let rig = rig("panic-limit");
        let config = LawConfig {
            max_restarts: 2,
            ..LawConfig::default()
        };
        let text = "hooke(p/tip, p/c, p/xy)";
        let armed = controller(text, 0);
        let mut law = start_with(&rig, "l", text, config).await;
        until(&rig, &mut law, |s| s.cycle >= 1).await;
        faults::panic_controller(&armed, u64::MAX);
        let s = until(&rig, &mut law, |s| s.phase == LawPhase::Failed).await;
        faults::disarm(&armed);
        assert_eq!(s.removed.len(), 1, "{s:?}");
        assert!(s.removed[0].contains("panicked"), "{:?}", s.removed);
        finished(&law).await;
        // The robot steps on with no new command: it stays where the last one put it.
        rig.robot.lock().unwrap().step();
        let held = tip(&rig);
        for _ in 0..20 {
            rig.robot.lock().unwrap().step();
            rig.services.feed().publish();
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        assert_eq!(tip(&rig), held, "no command after the law failed");
        assert!(
            !near(&rig, 0.1, -0.6),
            "stopped before it reached c: {held:?}"
        );
    });
}

/// The manager's state, read with a local call.
async fn manager_state(rig: &Rig) -> ManagerState {
    let uri = Uri::new("p", ServiceKind::Manager.as_str(), "laws").unwrap();
    let value = timeout(LIMIT, rig.node.call(&uri, Operation::Get))
        .await
        .unwrap()
        .unwrap();
    serde_json::from_value(value).unwrap()
}

/// Polls the manager (stepping the robot) until `done` holds.
async fn manager_until(rig: &Rig, done: impl Fn(&ManagerState) -> bool) -> ManagerState {
    timeout(LIMIT, async {
        loop {
            let s = manager_state(rig).await;
            if done(&s) {
                return s;
            }
            rig.robot.lock().unwrap().time += 0.01;
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    })
    .await
    .expect("the manager reached the state in time")
}

/// Issue 12: a law that fails after binding stays listed by its manager with why it failed.
#[test]
fn a_managed_law_that_fails_stays_listed_with_its_error() {
    block_on(async {
        let rig = rig("managed-fail");
        let config = LawConfig {
            max_restarts: 1,
            ..LawConfig::default()
        };
        let _manager = LawManager::serve(&rig.node, config).unwrap();
        let uri = Uri::new("p", ServiceKind::Manager.as_str(), "laws").unwrap();
        let start = Operation::Update {
            patch: json!({"start": {"name": "bad", "law": "hooke(p/broken, p/b, p/xy)"}}),
        };
        timeout(LIMIT, rig.node.call(&uri, start))
            .await
            .unwrap()
            .unwrap();
        let s = manager_until(&rig, |s| {
            s.laws
                .get("bad")
                .is_some_and(|l| l.phase == LawPhase::Failed)
        })
        .await;
        let error = s.laws["bad"].error.clone().expect("the failure says why");
        assert!(error.contains("3 values, got 1"), "{error}");
        // Still listed a while later; a `stop` of its name clears it.
        tokio::time::sleep(Duration::from_millis(300)).await;
        assert!(manager_state(&rig).await.laws.contains_key("bad"));
        let stop = Operation::Update {
            patch: json!({"stop": "bad"}),
        };
        timeout(LIMIT, rig.node.call(&uri, stop))
            .await
            .unwrap()
            .unwrap();
        manager_until(&rig, |s| s.laws.is_empty()).await;
        // The manager and the robot's own services refuse `drop`, and keep serving.
        for refused in [uri.clone(), Uri::new("p", "sensor", "tip").unwrap()] {
            let err = timeout(LIMIT, rig.node.call(&refused, Operation::Drop))
                .await
                .unwrap()
                .unwrap_err();
            assert!(
                matches!(err, NodeError::Remote { ref error, .. } if error.code == ErrorCode::Forbidden),
                "{refused}: {err}"
            );
            timeout(LIMIT, rig.node.call(&refused, Operation::Get))
                .await
                .unwrap()
                .unwrap();
        }
    });
}

/// Issue 12: a client creates a settable reference on a node through its manager, and a law
/// binds to it.
#[test]
fn a_client_creates_a_reference_through_the_manager() {
    block_on(async {
        let rig = rig("managed-ref");
        let _manager = LawManager::serve(&rig.node, LawConfig::default()).unwrap();
        let uri = Uri::new("p", ServiceKind::Manager.as_str(), "laws").unwrap();
        let call = |patch: serde_json::Value| {
            let (node, uri) = (&rig.node, &uri);
            async move {
                timeout(LIMIT, node.call(uri, Operation::Update { patch }))
                    .await
                    .unwrap()
            }
        };
        call(json!({"reference": {"name": "goal", "type": {"kind": "position"}, "value": [0.1, -0.2, 0.0]}}))
            .await
            .unwrap();
        let s = manager_until(&rig, |s| s.references.contains_key("goal")).await;
        assert_eq!(s.references["goal"], "cb/p/reference/goal");
        let goal = Uri::new("p", "reference", "goal").unwrap();
        let value = timeout(LIMIT, rig.node.call(&goal, Operation::Get))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(value["value"], json!([0.1, -0.2, 0.0]));
        // A value that does not fit its type is refused at once; a name already served is
        // refused in `errors`.
        let err =
            call(json!({"reference": {"name": "x", "type": {"kind": "position"}, "value": [1.0]}}))
                .await
                .unwrap_err();
        assert!(err.to_string().contains("3 values, got 1"), "{err}");
        call(json!({"reference": {"name": "a", "type": {"kind": "position"}, "value": null}}))
            .await
            .unwrap();
        let s = manager_until(&rig, |s| s.errors.contains_key("a")).await;
        assert!(s.errors["a"].contains("already served"), "{:?}", s.errors);
        // A law binds to the new reference and reaches it.
        let mut law = start(&rig, "to-goal", "hooke(p/tip, p/goal, p/xy)").await;
        until(&rig, &mut law, |s| s.phase == LawPhase::Quiescent).await;
        assert!(near(&rig, 0.1, -0.2), "{:?}", tip(&rig));
        law.stop().await;
        call(json!({"remove_reference": "goal"})).await.unwrap();
        manager_until(&rig, |s| s.references.is_empty()).await;
    });
}

/// A law reads a reference service from its notifications (no request each cycle): a client's
/// change reaches the running law, and a reference withdrawn under it reads as lost (`-`)
/// within the staleness limit, the effector holding.
#[test]
fn a_watched_reference_follows_its_changes_and_reads_lost_once_withdrawn() {
    block_on(async {
        let rig = rig("watched");
        let goal = |x: f64, y: f64| Signal::position(&Vector3::new(x, y, 0.0)).unwrap();
        let moving = serve_reference(&rig.node, "moving", goal(0.2, 0.1)).unwrap();
        let mut law = start(&rig, "follow", "hooke(p/tip, p/moving, p/xy)").await;
        until(&rig, &mut law, |s| s.phase == LawPhase::Quiescent).await;
        assert!(near(&rig, 0.2, 0.1), "{:?}", tip(&rig));
        let uri = Uri::new("p", "reference", "moving").unwrap();
        timeout(
            LIMIT,
            rig.node.call(
                &uri,
                Operation::Replace {
                    state: json!({"value": [-0.4, 0.3, 0.0]}),
                },
            ),
        )
        .await
        .unwrap()
        .unwrap();
        until(&rig, &mut law, |s| {
            s.phase == LawPhase::Quiescent && near(&rig, -0.4, 0.3)
        })
        .await;
        drop(moving);
        let lost = until(&rig, &mut law, |s| s.state.to_string() == "-").await;
        assert_eq!(lost.state.to_string(), "-");
        let held = tip(&rig);
        for _ in 0..5 {
            rig.robot.lock().unwrap().step();
            rig.services.feed().publish();
            law.next_status().await;
        }
        assert_eq!(tip(&rig), held, "nothing moves toward a lost reference");
        law.stop().await;
    });
}
