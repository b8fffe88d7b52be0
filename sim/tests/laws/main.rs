//! Control laws through services on the simulated robots, in one process and in lockstep: the
//! law runner reads the robot's frames, steps, commands its effectors' inboxes, and the test
//! steps the simulation (publishing its frame) between cycles, so every run is deterministic;
//! the actor path against the direct one, bit for bit.
//!
//! Hermetic: one node on a unix socket, multicast scouting off, every await under a timeout.

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use cb_actors::contract::LawPhase;
use cb_actors::law::phase_of;
use cb_actors::{Cycle, LawConfig, LawRunner, serve_reference, syntax};
use cb_runtime::node::{Node, NodeConfig};
use cb_services::signal::HeadingFrame;
use cb_services::{Signal, SignalType, State};
use cb_sim::{Model, Pace, Sim, SimConfig, SimHost};
use cb_testkit::{block_on, socket};
use tokio::time::timeout;

const LIMIT: Duration = Duration::from_secs(60);

struct Rig {
    node: Arc<Node>,
    host: SimHost,
    _refs: Vec<cb_runtime::node::ServiceHandle>,
}

fn rig(kind: Model, tag: &str) -> Result<Rig> {
    let world = kind.default_world();
    rig_in(kind, world, tag)
}

fn rig_in(kind: Model, world: cb_services::world::World, tag: &str) -> Result<Rig> {
    let node = Arc::new(Node::start(&NodeConfig::new(
        kind.name(),
        &[&socket(tag)],
        &[],
    ))?);
    let sim = Sim::new(&kind, world, SimConfig::default())?;
    let host = SimHost::start(&node, sim, Pace::Lockstep)?;
    Ok(Rig {
        node,
        host,
        _refs: Vec::new(),
    })
}

impl Rig {
    fn reference(&mut self, name: &str, signal: Signal) -> Result<()> {
        self._refs.push(serve_reference(&self.node, name, signal)?);
        Ok(())
    }

    /// Cycles `text` until it quiesces (or `max` cycles), stepping the simulation `steps` per
    /// cycle; returns the last state.
    async fn run(&self, text: &str, max: usize, steps: u64) -> Result<State> {
        let law = syntax::parse(text)?;
        let mut runner = LawRunner::bind(Arc::clone(&self.node), law, LawConfig::default())
            .await
            .context("bind")?;
        let mut last = State(Vec::new());
        for _ in 0..max {
            if let Cycle::Stepped(step) = runner.cycle().await {
                last = step.state.clone();
                if phase_of(&step.state) == LawPhase::Quiescent {
                    break;
                }
            }
            self.host.step(steps);
        }
        Ok(last)
    }
}

#[test]
fn track_centres_the_red_ball_in_the_left_camera() -> Result<()> {
    block_on(async {
        let mut rig = rig(Model::dexter(), "track")?;
        rig.host.with(|s| s.place("head", &[-0.2, 0.8]))?;
        let centre = image_centre()?;
        rig.reference("centre", centre)?;
        let seen = rig
            .host
            .with(|s| s.reading("left_camera.red").cloned())
            .unwrap();
        assert!(seen.value.is_some(), "the ball starts in view");
        let state = timeout(
            LIMIT,
            rig.run(
                "hooke(dexter/left_camera.red, dexter/centre, dexter/head)",
                400,
                2,
            ),
        )
        .await??;
        assert_eq!(state.to_string(), "1");
        let uv = rig
            .host
            .with(|s| s.reading("left_camera.red").cloned())
            .unwrap();
        let uv = uv.value.unwrap();
        assert!(uv.values().iter().all(|v| v.abs() < 0.01), "{uv:?}");
        Ok(())
    })
}

/// The centre of a camera's image: the reference a tracking law holds a heading at.
fn image_centre() -> Result<Signal> {
    let heading = SignalType::Heading {
        frame: HeadingFrame::ImagePlane,
    };
    Ok(Signal::new(heading, [0.0, 0.0])?)
}

/// Puts the head where both cameras see the red ball.
fn look_at_ball(rig: &Rig) -> Result<()> {
    rig.host.with(|s| s.place("head", &[-0.35, 0.95]))?;
    rig.host.step(1);
    let seen = rig.host.with(|s| s.reading("stereo.red").cloned()).unwrap();
    anyhow::ensure!(seen.value.is_some(), "both cameras see the ball");
    Ok(())
}

fn ball(rig: &Rig) -> cb_services::math::Vector3<f64> {
    rig.host
        .with(|s| s.world().get("red_ball").unwrap().pose().translation.vector)
}

fn hand(rig: &Rig, sensor: &str) -> cb_services::math::Vector3<f64> {
    let v = rig.host.with(|s| s.reading(sensor).cloned()).unwrap();
    let v = v.value.unwrap();
    let v = v.values();
    cb_services::math::Vector3::new(v[0], v[1], v[2])
}

const REACH: &str = "joint_centring(dexter/right_arm.joints, dexter/right_arm) \
                     <| hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)";

#[test]
fn reach_to_the_triangulated_ball_with_centring_subject_to_it() -> Result<()> {
    block_on(async {
        let rig = rig(Model::dexter(), "reach")?;
        look_at_ball(&rig)?;
        let state = timeout(LIMIT, rig.run(REACH, 3000, 2)).await??;
        let miss = (hand(&rig, "right_hand.position") - ball(&rig)).norm();
        assert!(
            miss < 0.005,
            "the hand is {miss} m from the ball (state {state})"
        );
        assert_eq!(state.0[0], cb_services::Predicate::Converged, "{state}");
        Ok(())
    })
}

#[test]
fn grab_closes_the_fingers_to_the_reference_force() -> Result<()> {
    block_on(async {
        let mut rig = rig(Model::dexter(), "grab")?;
        look_at_ball(&rig)?;
        timeout(LIMIT, rig.run(REACH, 3000, 2)).await??;
        rig.reference(
            "grip",
            Signal::new(SignalType::Contact { points: 3 }, [1.0; 3])?,
        )?;
        let state = timeout(
            LIMIT,
            rig.run(
                "hooke(dexter/right_hand.contact, dexter/grip, dexter/right_hand)",
                2000,
                2,
            ),
        )
        .await??;
        assert_eq!(state.to_string(), "1");
        let f = rig
            .host
            .with(|s| s.reading("right_hand.contact").cloned())
            .unwrap();
        let f = f.value.unwrap();
        assert!(
            f.values().iter().all(|v| (v - 1.0).abs() < 0.05),
            "forces {f:?}"
        );
        Ok(())
    })
}

#[test]
fn the_same_reach_binds_to_ubot5() -> Result<()> {
    block_on(async {
        let mut rig = rig(Model::ubot5(), "ubot")?;
        let target = ball(&rig);
        rig.reference("target", Signal::position(&target)?)?;
        let state = timeout(
            LIMIT,
            rig.run(
                "joint_centring(ubot5/right_arm.joints, ubot5/right_arm) \
                 <| hooke(ubot5/right_hand.position, ubot5/target, ubot5/right_arm)",
                3000,
                2,
            ),
        )
        .await??;
        let miss = (hand(&rig, "right_hand.position") - target).norm();
        assert!(
            miss < 0.005,
            "the hand is {miss} m from the ball (state {state})"
        );
        Ok(())
    })
}

#[test]
fn out_of_view_the_tracker_reads_absent_and_the_head_holds() -> Result<()> {
    block_on(async {
        let mut rig = rig(Model::dexter(), "lost")?;
        let centre = image_centre()?;
        rig.reference("centre", centre)?;
        let before = rig.host.with(|s| s.joints_of("head"))?;
        let state = timeout(
            LIMIT,
            rig.run(
                "hooke(dexter/left_camera.red, dexter/centre, dexter/head)",
                50,
                2,
            ),
        )
        .await??;
        assert_eq!(state.to_string(), "-");
        assert_eq!(rig.host.with(|s| s.joints_of("head"))?, before);
        Ok(())
    })
}

#[test]
fn ill_typed_and_unknown_resources_are_refused_at_bind_time() -> Result<()> {
    block_on(async {
        let mut rig = rig(Model::dexter(), "refuse")?;
        let centre = image_centre()?;
        rig.reference("centre", centre)?;
        let bind = |text: &str| {
            let node = Arc::clone(&rig.node);
            let law = syntax::parse(text).unwrap();
            async move {
                timeout(LIMIT, LawRunner::bind(node, law, LawConfig::default()))
                    .await
                    .unwrap()
                    .unwrap_err()
                    .to_string()
            }
        };
        let err = bind("hooke(dexter/right_hand.position, dexter/centre, dexter/right_arm)").await;
        assert!(
            err.contains("heading(image_plane)") && err.contains("position"),
            "{err}"
        );
        let err = bind("hooke(dexter/left_camera.red, dexter/centre, dexter/right_hand)").await;
        assert!(err.contains("right_hand"), "{err}");
        let err = bind("hooke(dexter/nothing, dexter/centre, dexter/head)").await;
        assert!(
            err.contains("no sensor `dexter/nothing`") && err.contains("dexter/head.joints"),
            "{err}"
        );
        let err = bind("hooke(elsewhere/eye, dexter/centre, dexter/head)").await;
        assert!(err.contains("serves none"), "{err}");
        Ok(())
    })
}

/// Issue 12: under the simulator's sensor noise a converged reach stays quiescent (the
/// predicate's hysteresis), where it used to flip between `0` and `1` every few cycles.
#[test]
fn a_converged_reach_stays_quiescent_under_sensor_noise() -> Result<()> {
    use cb_actors::Robot;
    use cb_actors::law::Snapshot;
    use cb_services::{BoundLaw, Predicate};
    let kind = Model::dexter();
    let mut sim = Sim::new(&kind, kind.default_world(), SimConfig::default())?;
    anyhow::ensure!(SimConfig::default().camera_noise > 0.0, "noise is on");
    sim.place("head", &[-0.35, 0.95])?;
    sim.step(1);
    let resources = sim.resources();
    let law = syntax::parse(
        "joint_centring(right_arm.joints, right_arm) <| \
         hooke(right_hand.position, stereo.red, right_arm)",
    )?;
    let mut law = BoundLaw::bind(law, &resources)?;
    let dt = sim.config().dt * 2.0;
    let mut reach = Vec::new();
    for _ in 0..1800 {
        let step = law.step(&Snapshot::of_robot(&sim, &resources), dt)?;
        for c in &step.commands {
            sim.command(&c.effector, &c.position)?;
        }
        sim.step(2);
        reach.push(step.state.0[0]);
    }
    let settled = &reach[300..];
    let active = settled
        .iter()
        .filter(|p| **p != Predicate::Converged)
        .count();
    assert_eq!(
        active,
        0,
        "the converged reach read active in {active} of {} noisy cycles",
        settled.len()
    );
    Ok(())
}

/// The reach law's trajectory, direct (read the simulation, step the bound law, command it) and
/// through the actors (the robot's frames, a `Law` supervisor, commands to its inbox), from the
/// same start: the same joint values, bit for bit, cycle after cycle.
#[test]
fn the_actor_path_gives_the_direct_trajectory_bit_for_bit() -> Result<()> {
    use cb_actors::law::Snapshot;
    use cb_actors::{Law, Robot};
    use cb_services::BoundLaw;
    const CYCLES: usize = 150;
    let local = "joint_centring(right_arm.joints, right_arm) \
                 <| hooke(right_hand.position, stereo.red, right_arm)";
    let start = || -> Result<Sim> {
        let mut sim = Sim::new(
            &Model::dexter(),
            Model::dexter().default_world(),
            SimConfig::default(),
        )?;
        sim.place("head", &[-0.35, 0.95])?;
        Ok(sim)
    };

    let mut sim = start()?;
    let resources = sim.resources();
    let mut law = BoundLaw::bind(syntax::parse(local)?, &resources)?;
    let mut direct = Vec::new();
    for _ in 0..CYCLES {
        let step = law.step(&Snapshot::of_robot(&sim, &resources), 0.01)?;
        for c in &step.commands {
            sim.command(&c.effector, &c.position)?;
        }
        sim.step(2);
        direct.push(sim.joints_of("right_arm")?);
    }
    assert!(
        direct[0] != direct[CYCLES - 1],
        "the arm moved: the comparison means something"
    );

    let node = Arc::new(Node::start(&NodeConfig::new(
        "dexter",
        &[&socket("bitwise")],
        &[],
    ))?);
    let host = SimHost::start(&node, start()?, Pace::Lockstep)?;
    let text = "joint_centring(dexter/right_arm.joints, dexter/right_arm) \
                <| hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)";
    let live = block_on(async {
        let config = LawConfig {
            stale_after: None,
            ..LawConfig::default()
        };
        let mut law = Law::start(Arc::clone(&node), "bitwise", syntax::parse(text)?, config)
            .await
            .context("bind")?;
        let mut live = Vec::new();
        for cycle in 1..=CYCLES as u64 {
            // The supervisor cycles once on each frame; then the test steps the robot.
            timeout(LIMIT, async {
                while law.next_status().await.is_some_and(|s| s.cycle < cycle) {}
            })
            .await?;
            host.step(2);
            live.push(host.with(|s| s.joints_of("right_arm"))?);
        }
        law.stop().await;
        anyhow::Ok(live)
    })?;
    for (i, (d, l)) in direct.iter().zip(&live).enumerate() {
        assert_eq!(d, l, "cycle {i}: the paths part");
    }
    Ok(())
}

mod potentials;
mod world;
