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
        let centre = Signal::new(
            SignalType::Heading {
                frame: HeadingFrame::ImagePlane,
            },
            [0.0, 0.0],
        )?;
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

/// Issue 15, item 3: manipulability runs on the robots through their services (the law builds
/// each arm's chain from the robot service's `kinematics`) and on the direct path (the robot's
/// own chains), the same numbers on both, and it raises the arm's manipulability; on a robot of
/// one's own too.
#[test]
fn manipulability_runs_on_each_robot_through_its_services() -> Result<()> {
    use cb_actors::Robot;
    use cb_actors::law::Snapshot;
    use cb_services::BoundLaw;
    let pedestal = Model::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../examples/robots/pedestal6.robot.toml"),
        None,
    )?;
    for (model, arm) in [
        (Model::dexter(), "right_arm"),
        (Model::dexter(), "left_arm"),
        (Model::ubot5(), "right_arm"),
        (pedestal, "arm"),
    ] {
        let node = model.name().to_string();
        let text = format!("manipulability({node}/{arm}.joints, {node}/{arm})");
        let rig = rig(model.clone(), &format!("manip-{arm}"))?;
        let phis: Vec<f64> = block_on(async {
            let law = syntax::parse(&text)?;
            let mut runner = LawRunner::bind(Arc::clone(&rig.node), law, LawConfig::default())
                .await
                .context("bind")?;
            let mut phis = Vec::new();
            for _ in 0..200 {
                match timeout(LIMIT, runner.cycle()).await? {
                    Cycle::Stepped(step) => phis.push(
                        step.controllers[0]
                            .phi
                            .with_context(|| format!("{text}: absent ({:?})", step.state))?,
                    ),
                    Cycle::Idle => {}
                    other => anyhow::bail!("{text}: {other:?}"),
                }
                rig.host.step(2);
            }
            anyhow::Ok(phis)
        })?;
        assert!(
            phis.last() < phis.first(),
            "{text}: phi = -manipulability falls: {:?} .. {:?}",
            phis.first(),
            phis.last()
        );
        // The direct path: the same first value from the robot's own chain.
        let sim = Sim::new(&model, model.default_world(), SimConfig::default())?;
        let local = syntax::parse(&format!("manipulability({arm}.joints, {arm})"))?;
        let mut bound = BoundLaw::bind(local, &sim.resources())?;
        let step = bound.step(&Snapshot::of_robot(&sim, &sim.resources()), 0.01)?;
        assert_eq!(step.controllers[0].phi, phis.first().copied(), "{text}");
    }
    Ok(())
}

#[test]
fn out_of_view_the_tracker_reads_absent_and_the_head_holds() -> Result<()> {
    block_on(async {
        let mut rig = rig(Model::dexter(), "lost")?;
        let centre = Signal::new(
            SignalType::Heading {
                frame: HeadingFrame::ImagePlane,
            },
            [0.0, 0.0],
        )?;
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
        let centre = Signal::new(
            SignalType::Heading {
                frame: HeadingFrame::ImagePlane,
            },
            [0.0, 0.0],
        )?;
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

/// Issue 15, item 3: the harmonic potential on the robots through their services. The law
/// takes each robot's planning grid from its robot service and plans toward a sensed goal
/// (Dexter's triangulated ball; on uBot-5 a reference at the ball): the hand descends the
/// field to the ball and comes to rest within the margin of the table it lies on, never in the
/// table; the first value is the direct path's (the robot's own grid). With manipulability,
/// joint centring and Hooke's law (the tests above), every potential runs on both robots.
#[test]
fn harmonic_reaches_the_ball_on_each_robot_through_its_services() -> Result<()> {
    use cb_actors::Robot;
    use cb_actors::law::Snapshot;
    use cb_services::BoundLaw;
    for (model, goal) in [(Model::dexter(), "stereo.red"), (Model::ubot5(), "target")] {
        let node = model.name().to_string();
        let mut rig = rig(model.clone(), &format!("harmonic-{node}"))?;
        let target = ball(&rig);
        if node == "dexter" {
            look_at_ball(&rig)?;
        } else {
            rig.reference("target", Signal::position(&target)?)?;
        }
        let table = rig.host.with(|s| {
            let t = s.world().get("table").unwrap();
            t.shape().compute_aabb(t.pose()).maxs.z
        });
        let text = format!("harmonic({node}/right_hand.position, {node}/{goal}, {node}/right_arm)");
        let (phis, state) = block_on(async {
            let law = syntax::parse(&text)?;
            let mut runner = LawRunner::bind(Arc::clone(&rig.node), law, LawConfig::default())
                .await
                .context("bind")?;
            let mut phis = Vec::new();
            let mut state = State(Vec::new());
            for _ in 0..3000 {
                match timeout(LIMIT, runner.cycle()).await? {
                    Cycle::Stepped(step) => {
                        phis.push(
                            step.controllers[0]
                                .phi
                                .with_context(|| format!("{text}: absent ({})", step.state))?,
                        );
                        state = step.state.clone();
                        if phase_of(&step.state) == LawPhase::Quiescent {
                            break;
                        }
                    }
                    Cycle::Idle => {}
                    other => anyhow::bail!("{text}: {other:?}"),
                }
                rig.host.step(2);
                let h = hand(&rig, "right_hand.position");
                anyhow::ensure!(h.z > table, "{text}: the hand went into the table at {h}");
            }
            anyhow::Ok((phis, state))
        })?;
        assert_eq!(
            state.0[0],
            cb_services::Predicate::Converged,
            "{text}: {state}"
        );
        let miss = (hand(&rig, "right_hand.position") - target).norm();
        assert!(miss < 0.09, "{text}: the hand ended {miss} m from the ball");
        assert!(
            phis.last() < phis.first() && *phis.last().unwrap() < 0.1,
            "{text}: phi falls to the goal: {:?} .. {:?}",
            phis.first(),
            phis.last()
        );
        // The direct path: the same first value from the robot's own grid.
        let mut sim = Sim::new(&model, model.default_world(), SimConfig::default())?;
        let local = if node == "dexter" {
            sim.place("head", &[-0.35, 0.95])?;
            sim.step(1);
            syntax::parse("harmonic(right_hand.position, stereo.red, right_arm)")?
        } else {
            syntax::parse("harmonic(right_hand.position, target, right_arm)")?
        };
        let mut resources = sim.resources();
        let mut snapshot = Snapshot::of_robot(&sim, &resources);
        if node != "dexter" {
            resources.add(cb_services::Resource::new(
                cb_services::ResourceName::new("target")?,
                cb_services::Role::Reference,
                SignalType::Position,
            ))?;
            snapshot.insert_signal(
                cb_services::ResourceName::new("target")?,
                Signal::position(&target)?,
            );
        }
        let mut bound = BoundLaw::bind(local, &resources)?;
        let step = bound.step(&snapshot, 0.01)?;
        let first = step.controllers[0]
            .phi
            .context("the direct path reads absent")?;
        assert!(
            (first - phis[0]).abs() <= 1e-9 * first.abs().max(1.0),
            "{text}: direct {first}, through services {}",
            phis[0]
        );
    }
    Ok(())
}

/// A running law plans on its robot's grids as they are now: an obstacle added under it is in
/// the next cycle's field (the robot's frames carry its planning revision, and the law fetches
/// the grids again when it moves), as it is at once on the direct path, which reads the robot's
/// own grids. The obstacle stands behind the ball, out of the cameras' way, and changes the
/// field at the hand.
#[test]
fn a_running_harmonic_law_plans_on_the_grids_after_the_world_changes() -> Result<()> {
    use cb_actors::Robot;
    use cb_actors::law::Snapshot;
    use cb_services::BoundLaw;
    use cb_services::math::{Isometry3, Vector3};
    use cb_services::world::{Body, cuboid};
    let rig = rig(Model::dexter(), "harmonic-replan")?;
    look_at_ball(&rig)?;
    // The direct path's value on a simulation as it stands.
    let direct = |sim: &Sim| -> Result<f64> {
        let resources = sim.resources();
        let law = syntax::parse("harmonic(right_hand.position, stereo.red, right_arm)")?;
        let mut bound = BoundLaw::bind(law, &resources)?;
        let step = bound.step(&Snapshot::of_robot(sim, &resources), 0.01)?;
        step.controllers[0]
            .phi
            .context("the direct path reads absent")
    };
    let text = "harmonic(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)";
    block_on(async {
        let law = syntax::parse(text)?;
        let mut runner = LawRunner::bind(Arc::clone(&rig.node), law, LawConfig::default())
            .await
            .context("bind")?;
        let first = first_phi(&mut runner).await?;
        anyhow::ensure!(
            (first - rig.host.with(|s| direct(s))?).abs() <= 1e-9 * first.abs().max(1.0),
            "the paths agree before the change"
        );
        let before = rig.host.with(|s| s.planning_revision());
        // The same simulation without the obstacle, stepped alike: the field the law would
        // keep if it did not fetch the grids again.
        let mut without = rig.host.with(|s| s.clone());
        let at = ball(&rig) + Vector3::new(0.14, 0.0, 0.02);
        rig.host
            .with(|s| -> Result<(), cb_services::world::WorldError> {
                s.world_mut().add(Body::obstacle(
                    "crate",
                    cuboid(Vector3::new(0.05, 0.05, 0.05))?,
                    Isometry3::translation(at.x, at.y, at.z),
                )?)
            })?;
        rig.host.step(2);
        without.step(2);
        anyhow::ensure!(
            rig.host.with(|s| s.planning_revision()) > before,
            "the grid was rasterized again"
        );
        let (new, old) = (rig.host.with(|s| direct(s))?, direct(&without)?);
        anyhow::ensure!(
            (new - old).abs() > 1e-6 * new.abs().max(1e-3),
            "the obstacle changes the field at the hand: {old} then {new}"
        );
        let live = first_phi(&mut runner).await?;
        anyhow::ensure!(
            (live - new).abs() <= 1e-9 * new.abs().max(1.0),
            "the law plans on the new grid: {live}, the direct path {new} (the old grid {old})"
        );
        anyhow::Ok(())
    })
}

/// One cycle of `runner`: its first controller's value.
async fn first_phi(runner: &mut LawRunner) -> Result<f64> {
    match timeout(LIMIT, runner.cycle()).await? {
        Cycle::Stepped(step) => step.controllers[0]
            .phi
            .with_context(|| format!("absent ({})", step.state)),
        other => anyhow::bail!("{other:?}"),
    }
}

/// Issue 15, item 4 (the first part): uBot-5 drives. A ball beyond arm's length, on the far
/// table past the low box: the harmonic controller on the base's position, planned over the
/// floor's grid toward the ball, drives the base around the near table and the box (its
/// footprint never touching them) and stops beside the far table; from there Hooke's law
/// reaches the ball with the right arm.
#[test]
fn ubot5_drives_around_the_box_to_a_ball_beyond_its_reach_and_reaches_it() -> Result<()> {
    use cb_services::math::{Isometry3, Point3, Vector3};
    let model = Model::ubot5();
    let mut world = model.default_world();
    let ball = Vector3::new(1.53, -0.15, 0.335);
    world.set_pose("red_ball", Isometry3::translation(ball.x, ball.y, ball.z))?;
    let mut rig = rig_in(model, world.clone(), "drive")?;
    rig.reference("target", Signal::position(&ball)?)?;
    let reach_before = (hand(&rig, "right_hand.position") - ball).norm();
    let drive = "harmonic(ubot5/base.position, ubot5/target, ubot5/base)";
    let (state, [lowest, highest]) = block_on(async {
        let law = syntax::parse(drive)?;
        let mut runner = LawRunner::bind(Arc::clone(&rig.node), law, LawConfig::default())
            .await
            .context("bind")?;
        let mut state = State(Vec::new());
        let mut span = [f64::INFINITY, f64::NEG_INFINITY];
        for _ in 0..6000 {
            match timeout(LIMIT, runner.cycle()).await? {
                Cycle::Stepped(step) => {
                    state = step.state.clone();
                    if phase_of(&step.state) == LawPhase::Quiescent {
                        break;
                    }
                }
                Cycle::Idle => {}
                other => anyhow::bail!("{drive}: {other:?}"),
            }
            rig.host.step(2);
            let base = hand(&rig, "base.position");
            span = [span[0].min(base.y), span[1].max(base.y)];
            let p = Point3::new(base.x, base.y, 0.1);
            for b in ["box", "table", "far_table"] {
                let body = world.get(b).unwrap();
                // The footprint's distance, whatever the body's height: on the floor's plane.
                let top = body.pose().translation.vector.z;
                let d = body.distance_to_point(&Point3::new(p.x, p.y, top));
                anyhow::ensure!(
                    d >= 0.18,
                    "{drive}: the base came {d} m from the {b} at {base}"
                );
            }
        }
        anyhow::Ok((state, span))
    })?;
    assert_eq!(
        state.0[0],
        cb_services::Predicate::Converged,
        "{drive}: {state}"
    );
    let base = hand(&rig, "base.position");
    let apart = (base - ball).xy().norm();
    assert!(
        apart < 0.4,
        "{drive}: the base stopped {apart} m from the ball, at {base}"
    );
    // The box spans y -0.7..0.3: round it one way or the other.
    assert!(
        highest > 0.3 + 0.18 || lowest < -0.7 - 0.18,
        "{drive}: did not go round the box: y {lowest}..{highest}"
    );
    assert!(
        reach_before > 1.0,
        "the ball started beyond reach ({reach_before} m)"
    );
    let reach = "joint_centring(ubot5/right_arm.joints, ubot5/right_arm) \
                 <| hooke(ubot5/right_hand.position, ubot5/target, ubot5/right_arm)";
    let state = block_on(async { timeout(LIMIT, rig.run(reach, 3000, 2)).await? })?;
    let miss = (hand(&rig, "right_hand.position") - ball).norm();
    assert!(
        miss < 0.01,
        "the hand is {miss} m from the ball (state {state})"
    );
    Ok(())
}

/// A client changes the robot's world through its robot service (`update` with `move`): an
/// obstacle moved into the arm's grid is rasterized again from the next step (a new planning
/// revision, which every frame carries); an object moved is where it was put, turned as it
/// was. Bad moves are refused with what is wrong, and nothing changes.
#[test]
fn a_client_moves_the_robots_world_through_its_robot_service() -> Result<()> {
    use cb_actors::Robot;
    use cb_runtime::node::NodeError;
    use cb_runtime::wire::{ErrorCode, Operation, Uri};
    use serde_json::json;
    let rig = rig(Model::dexter(), "move-body")?;
    let robot = Uri::new("dexter", "robot", "dexter")?;
    let update = |patch: serde_json::Value| Operation::Update { patch };
    block_on(async {
        let before = rig.host.with(|s| s.planning_revision());
        rig.node
            .call(
                &robot,
                update(json!({"move": {"body": "post", "position": [0.62, -0.3, 0.9]}})),
            )
            .await?;
        rig.host.step(1);
        let after = rig.host.with(|s| s.planning_revision());
        anyhow::ensure!(
            after > before,
            "the grids follow the post: {before} then {after}"
        );
        let info = rig.node.call(&robot, Operation::Get).await?;
        anyhow::ensure!(
            info["planning_revision"] == json!(after),
            "{}",
            info["planning_revision"]
        );

        let turned = rig
            .host
            .with(|s| s.world().get("blue_block").map(|b| b.pose().rotation));
        rig.node
            .call(
                &robot,
                update(json!({"move": {"body": "blue_block", "position": [0.6, 0.1, 0.73]}})),
            )
            .await?;
        rig.host.step(1);
        let moved = rig
            .host
            .with(|s| s.world().get("blue_block").map(|b| *b.pose()));
        let moved = moved.context("the block is there")?;
        anyhow::ensure!(
            (moved.translation.vector - cb_services::math::Vector3::new(0.6, 0.1, 0.73)).norm()
                < 1e-12
                && Some(moved.rotation) == turned,
            "the block moved, turned as it was: {moved:?}"
        );
        anyhow::ensure!(
            rig.host.with(|s| s.planning_revision()) == after,
            "an object occupies no grid"
        );

        for (patch, expected) in [
            (
                json!({"move": {"body": "unicorn", "position": [0.6, 0.0, 0.8]}}),
                "no body named `unicorn`; the bodies are: table, red_ball",
            ),
            (
                json!({"move": {"body": "post", "position": [0.6, 0.0]}}),
                "a robot service takes",
            ),
            (
                json!({"move": {"body": "post"}}),
                "missing field `position`",
            ),
            (
                json!({"move": {"body": "post", "position": [0.6, 0.0, 0.8], "spin": 1}}),
                "unknown field `spin`",
            ),
            (json!({"teleport": {}}), "unknown field `teleport`"),
            (json!("post"), "a robot service takes"),
        ] {
            match rig.node.call(&robot, update(patch.clone())).await {
                Err(NodeError::Remote { error, .. }) => {
                    anyhow::ensure!(error.code == ErrorCode::InvalidState, "{patch}: {error:?}");
                    anyhow::ensure!(
                        error.message.contains(expected),
                        "{patch}: {}",
                        error.message
                    );
                }
                other => anyhow::bail!("{patch} was not refused: {other:?}"),
            }
        }
        rig.host.step(1);
        anyhow::ensure!(
            rig.host.with(|s| s.planning_revision()) == after,
            "a refused move changes nothing"
        );
        match rig
            .node
            .call(&robot, Operation::Replace { state: json!({}) })
            .await
        {
            Err(NodeError::Remote { error, .. }) if error.code == ErrorCode::InvalidState => {}
            other => anyhow::bail!("a replace was not refused: {other:?}"),
        }
        anyhow::Ok(())
    })
}
