//! A running law and the robot's world changing under it: obstacles added by the program that
//! embeds the simulation, or moved by a client through the robot service.

use super::*;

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
