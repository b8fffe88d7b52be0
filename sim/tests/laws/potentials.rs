//! The potentials that need more than the sensors give on the robots, through their services:
//! manipulability (each arm's chain from the robot service) and the harmonic potential (the
//! robot's planning grids), on Dexter, uBot-5 and a robot of one's own.

use super::*;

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
