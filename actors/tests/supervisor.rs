//! The law supervisor over services: laws changed while they run, one-for-one restarts with a
//! limit, failure when nothing is left, clean stops. The robot is a two-joint point in the plane
//! served on one node; the test steps it between cycles (lockstep), so runs are deterministic.
//!
//! Hermetic: one node on a unix socket, multicast scouting off, every await under a timeout.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use cb_actors::contract::{EffectorStatus, LawPhase, LawStatus, Range, ServiceKind};
use cb_actors::robot::CommandError;
use cb_actors::{Law, LawConfig, Robot, Sensed, serve_reference, serve_robot, syntax};
use cb_runtime::node::{JsonService, Node, NodeConfig};
use cb_runtime::wire::Contract;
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
    _services: cb_actors::RobotServices,
}

fn rig(tag: &str) -> Rig {
    let link = socket(&format!("sup-{tag}"));
    let node = Arc::new(Node::start(&NodeConfig::new("p", &[&link], &[])).unwrap());
    let robot = Arc::new(Mutex::new(Point {
        q: [0.0, 0.0],
        target: [0.0, 0.0],
        time: 0.0,
    }));
    let services = serve_robot(&node, &robot).unwrap();
    let goal = |x: f64, y: f64| Signal::position(&Vector3::new(x, y, 0.0)).unwrap();
    let centre = Signal::new(SignalType::configuration("point", 2), [0.0, 0.0]).unwrap();
    let mut handles = vec![
        serve_reference(&node, "a", goal(0.5, 0.2)).unwrap(),
        serve_reference(&node, "b", goal(-0.3, 0.4)).unwrap(),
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
        _services: services,
    }
}

/// Steps the robot between statuses until `done` holds for one.
async fn until(rig: &Rig, law: &mut Law, done: impl Fn(&LawStatus) -> bool) -> LawStatus {
    timeout(LIMIT, async {
        loop {
            rig.robot.lock().unwrap().step();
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

const TO_A: &str = "hooke(p/tip, p/a, p/xy)";
const TO_B: &str = "hooke(p/tip, p/b, p/xy)";

#[test]
fn a_running_law_takes_new_controllers_reorders_and_drops_them() {
    block_on(async {
        let rig = rig("rebind");
        let config = LawConfig::default();
        let mut law = Law::start(
            Arc::clone(&rig.node),
            "l",
            syntax::parse(TO_A).unwrap(),
            config,
        )
        .await
        .unwrap();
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
        law.stop().await;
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
        let mut law = Law::start(
            Arc::clone(&rig.node),
            "l",
            syntax::parse(&text).unwrap(),
            config,
        )
        .await
        .unwrap();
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
        timeout(LIMIT, async {
            while !law.is_finished() {
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        })
        .await
        .unwrap();
    });
}
