//! The harmonic controller on planned fields (issue 5): a planar base around a wall, the Panda's
//! hand over one with joint centring subject-to it, and absence where there is no field.

use super::*;
use crate::harmonic::{GridFrame, HarmonicField, SolverConfig};
use crate::kinematics::RobotModel;
use crate::math::{Isometry3, Point3, Vector3};
use crate::plant::ChainPlant;
use crate::potential::PotentialKind;
use crate::predicate::Predicate;
use crate::resource::ControllerSpec;
use crate::world::{Body, Occupancy, World, cuboid};

use super::tests::{centring, name};

fn harmonic(chain: &str) -> ControllerSpec {
    ControllerSpec {
        potential: PotentialKind::Harmonic,
        feedback: name(&format!("{chain}/position")),
        reference: None,
        effector: name(chain),
    }
}

/// A base on two prismatic joints (x, then y), its reference point 0.2 m up.
const PLANAR: &str = r#"<robot name="planar">
  <link name="floor"/><link name="carriage"/><link name="body"/>
  <joint name="x" type="prismatic">
    <parent link="floor"/><child link="carriage"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="y" type="prismatic">
    <origin xyz="0 0 0.2"/><parent link="carriage"/><child link="body"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
</robot>"#;

fn position(plant: &ChainPlant) -> Point3<f64> {
    Point3::from(*plant.kinematics().position())
}

/// Runs `law` until every controller is quiescent or `max` steps pass, checking after every step
/// that the tip is in a free cell and at least `clearance` from every obstacle of `world`.
/// Returns the number of steps, the smallest distance to an obstacle seen and the tip's path.
fn run_clear(
    plant: &mut ChainPlant,
    law: ControlLaw,
    occupancy: &Occupancy,
    world: &World,
    clearance: f64,
    max: usize,
) -> (usize, f64, Vec<Point3<f64>>) {
    let mut bound = BoundLaw::bind(law, &plant.resources()).unwrap();
    let mut closest = f64::INFINITY;
    let mut path = vec![position(plant)];
    for steps in 1..=max {
        let step = bound.step(plant, 0.01).unwrap();
        plant.apply(&step).unwrap();
        let p = position(plant);
        path.push(p);
        let cell = occupancy
            .frame()
            .cell_of(&p)
            .expect("the tip left the grid");
        assert_eq!(
            occupancy.is_occupied(cell),
            Some(false),
            "step {steps}: the tip entered occupied cell {cell} at {p}"
        );
        let (_, d) = world.nearest_obstacle(&p).unwrap();
        closest = closest.min(d);
        assert!(
            d >= clearance,
            "step {steps}: {d} m from an obstacle at {p}"
        );
        if step
            .controllers
            .iter()
            .all(|c| c.predicate == Predicate::Converged)
        {
            return (steps, closest, path);
        }
    }
    (max, closest, path)
}

/// Issue 5: a planar base descends the field around a wall to the goal, never entering an
/// occupied cell (so never nearer the wall than its radius).
#[test]
fn a_planar_base_goes_around_a_wall_to_the_goal() {
    let model = RobotModel::from_urdf_str(PLANAR).unwrap();
    let mut base = ChainPlant::new(model.chain("body").unwrap(), "base", &[-0.6, -0.4]).unwrap();
    let mut world = World::new();
    // A wall across the straight line, open above y = 0.5.
    let wall = cuboid(Vector3::new(0.1, 0.75, 0.5)).unwrap();
    world
        .add(Body::obstacle("wall", wall, Isometry3::translation(0.0, -0.25, 0.5)).unwrap())
        .unwrap();
    let radius = 0.1;
    let frame = GridFrame::planar([-1.0, -1.0], 0.05, [40, 40], [0.0, 0.5]).unwrap();
    let occupancy = world.occupancy(frame, radius).unwrap();
    // A goal at a cell centre, behind the wall.
    let goal = Point3::new(0.625, -0.375, 0.2);
    let field = occupancy.plan(&[goal], &SolverConfig::default()).unwrap();
    base.set_field(field);
    let law = ControlLaw::prioritized([harmonic("base")]);
    let (steps, closest, path) = run_clear(&mut base, law, &occupancy, &world, radius, 1500);
    let highest = path.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max);
    let error = (position(&base) - goal).norm();
    assert!(
        error < 1e-3,
        "ended {error} m from the goal after {steps} steps"
    );
    assert!(steps < 1500, "did not quiesce");
    assert!(highest > 0.5 + radius, "went no higher than {highest}");
    assert!(closest >= radius);
}

/// The Panda, its hand at `start`'s pose, behind a wall from a goal; a 5 cm grid.
fn panda_over_a_wall() -> (ChainPlant, World, Occupancy, Point3<f64>) {
    let model = RobotModel::from_urdf_str(include_str!("../../../models/panda.urdf")).unwrap();
    let arm = ChainPlant::new(
        model.chain("panda_hand").unwrap(),
        "arm",
        &[-0.7, 0.0, 0.0, -2.2, 0.0, 1.5, 0.7],
    )
    .unwrap();
    let mut world = World::new();
    let wall = cuboid(Vector3::new(0.2, 0.03, 0.3)).unwrap();
    world
        .add(Body::obstacle("wall", wall, Isometry3::translation(0.4, 0.0, 0.3)).unwrap())
        .unwrap();
    let frame = GridFrame::volume(Point3::new(0.0, -0.5, 0.0), 0.05, [16, 20, 18]).unwrap();
    let occupancy = world.occupancy(frame, 0.03).unwrap();
    let goal = Point3::new(0.425, 0.325, 0.325);
    (arm, world, occupancy, goal)
}

/// Issue 5: the hand descends the field over the wall with joint centring subject-to it and
/// reaches the goal. In the strict projection it converges onto the goal, better centred than the
/// harmonic controller alone leaves it; in the paper's, the inferior holds the superior at an
/// offset of the order of its own step (see [`Projection`]), here within a cell of the goal.
#[test]
fn the_hand_reaches_over_a_wall_with_centring_subject_to_it() {
    let (arm, world, occupancy, goal) = panda_over_a_wall();
    assert!(position(&arm).y < -0.2, "the hand starts behind the wall");
    let field = occupancy.plan(&[goal], &SolverConfig::default()).unwrap();
    let field = std::sync::Arc::new(field);
    let ranges = arm.chain().ranges();
    let mut centred = Vec::new();
    for (laws, projection, tolerance) in [
        (vec![harmonic("arm")], Projection::Task, 1e-3),
        (vec![harmonic("arm"), centring()], Projection::Task, 1e-3),
        (
            vec![harmonic("arm"), centring()],
            Projection::Gradient,
            0.05,
        ),
    ] {
        let mut plant = arm.clone();
        plant.set_field(field.clone());
        let mut law = ControlLaw::prioritized(laws);
        law.projection = projection;
        let n = law.controllers.len();
        let (steps, closest, path) = run_clear(&mut plant, law, &occupancy, &world, 0.03, 2000);
        let error = (position(&plant) - goal).norm();
        assert!(
            error < tolerance,
            "{n} controllers, {projection:?}: ended {error} m from the goal after {steps} steps"
        );
        assert!(closest >= 0.03);
        assert!(
            path.iter().any(|p| p.z > 0.6),
            "{n} controllers, {projection:?}: did not go over the wall"
        );
        centred.push(
            crate::potential::joint_centring(plant.q(), &ranges)
                .unwrap()
                .phi,
        );
    }
    assert!(
        centred[1] < centred[0],
        "centring subject-to the harmonic controller ended at {} against {} without it",
        centred[1],
        centred[0]
    );
}

/// Without a field, or outside it, the harmonic controller reads absent and the arm holds.
#[test]
fn no_field_reads_absent() {
    let (mut arm, _, occupancy, goal) = panda_over_a_wall();
    let law = ControlLaw::prioritized([harmonic("arm")]);
    let mut bound = BoundLaw::bind(law, &arm.resources()).unwrap();
    let step = bound.step(&arm, 0.01).unwrap();
    assert_eq!(step.state.to_string(), "-");
    assert_eq!(step.commands[0].position, arm.q());
    // A field that does not cover the hand.
    let far = GridFrame::volume(Point3::new(2.0, 2.0, 2.0), 0.05, [4, 4, 4]).unwrap();
    let elsewhere = World::new()
        .occupancy(far, 0.0)
        .unwrap()
        .plan(&[Point3::new(2.1, 2.1, 2.1)], &SolverConfig::default())
        .unwrap();
    arm.set_field(elsewhere);
    let step = bound.step(&arm, 0.01).unwrap();
    assert_eq!(step.state.to_string(), "-");
    assert_eq!(step.commands[0].position, arm.q());
    // The field over the hand: active, and the hand moves.
    let field: HarmonicField = occupancy.plan(&[goal], &SolverConfig::default()).unwrap();
    arm.set_field(field);
    let step = bound.step(&arm, 0.01).unwrap();
    assert_eq!(step.state.to_string(), "0");
    assert!(
        step.controllers[0]
            .phi
            .is_some_and(|p| p.is_finite() && p > 0.0)
    );
    assert_ne!(step.commands[0].position, arm.q());
    arm.clear_field();
    assert_eq!(bound.step(&arm, 0.01).unwrap().state.to_string(), "-");
}

fn harmonic_to(chain: &str, goal: &str) -> ControllerSpec {
    ControllerSpec {
        reference: Some(name(goal)),
        ..harmonic(chain)
    }
}

fn goal_signal(p: &Point3<f64>) -> crate::signal::Signal {
    crate::signal::Signal::new(crate::signal::SignalType::Position, vec![p.x, p.y, p.z]).unwrap()
}

/// Issue 15, item 3: with a goal reference the controller plans its own field over the world's
/// occupancy the plant gives, reaches the goal over the wall as with a field given whole, and
/// plans again only when the goal moves to another cell or the world changes (from the last
/// plan: a warm start).
#[test]
fn the_hand_plans_its_own_field_toward_a_goal_reference() {
    let (mut arm, mut world, occupancy, goal) = panda_over_a_wall();
    let occupancy = std::sync::Arc::new(occupancy);
    arm.set_occupancy(std::sync::Arc::clone(&occupancy));
    arm.set_reference("goal", goal_signal(&goal)).unwrap();
    let law = ControlLaw::prioritized([harmonic_to("arm", "goal")]);
    let mut bound = BoundLaw::bind(law.clone(), &arm.resources()).unwrap();
    let mut plant = arm.clone();
    let mut steps = 0;
    let mut over = false;
    while steps < 2000 {
        let step = bound.step(&plant, 0.01).unwrap();
        plant.apply(&step).unwrap();
        steps += 1;
        let p = position(&plant);
        over |= p.z > 0.6;
        let (_, d) = world.nearest_obstacle(&p).unwrap();
        assert!(d >= 0.03, "step {steps}: {d} m from the wall at {p}");
        if step.state.to_string() == "1" {
            break;
        }
    }
    let error = (position(&plant) - goal).norm();
    assert!(
        error < 1e-3,
        "ended {error} m from the goal after {steps} steps"
    );
    assert!(over, "did not go over the wall");
    assert_eq!(
        bound.controllers()[0].plans(),
        1,
        "one plan for a goal that stays"
    );
    // Within its cell the goal is the same plan; in another cell, a new one.
    let mut bound = BoundLaw::bind(law, &arm.resources()).unwrap();
    bound.step(&arm, 0.01).unwrap();
    arm.set_reference("goal", goal_signal(&(goal + Vector3::new(0.01, 0.0, 0.0))))
        .unwrap();
    bound.step(&arm, 0.01).unwrap();
    assert_eq!(bound.controllers()[0].plans(), 1);
    let moved = goal + Vector3::new(0.1, 0.0, 0.0);
    arm.set_reference("goal", goal_signal(&moved)).unwrap();
    let step = bound.step(&arm, 0.01).unwrap();
    assert_eq!(bound.controllers()[0].plans(), 2);
    let cold = occupancy.plan(&[moved], &SolverConfig::default()).unwrap();
    let phi = cold.evaluate(&position(&arm)).unwrap().phi;
    let planned = step.controllers[0].phi.unwrap();
    assert!(
        (planned - phi).abs() <= 1e-6 * phi,
        "the warm plan gives {planned}, a cold one {phi}"
    );
    // Back to the first cell, and to the second again (a goal whose estimate swings between
    // two cells): the plans kept for them, no new one.
    for at in [goal, moved, goal] {
        arm.set_reference("goal", goal_signal(&at)).unwrap();
        bound.step(&arm, 0.01).unwrap();
        assert_eq!(
            bound.controllers()[0].plans(),
            2,
            "the plan for {at} was kept"
        );
    }
    // The world changes (the wall moves): a new occupancy, a new plan.
    world
        .set_pose("wall", Isometry3::translation(0.4, 0.05, 0.3))
        .unwrap();
    let frame = *occupancy.frame();
    arm.set_occupancy(world.occupancy(frame, 0.03).unwrap());
    bound.step(&arm, 0.01).unwrap();
    assert_eq!(bound.controllers()[0].plans(), 3);
}

/// A goal the planner cannot take, or no occupancy, reads absent and the arm holds; the law
/// goes on and plans once the goal is back.
#[test]
fn a_goal_outside_the_grid_or_no_world_reads_absent() {
    let (mut arm, _, occupancy, goal) = panda_over_a_wall();
    arm.set_reference("goal", goal_signal(&goal)).unwrap();
    let law = ControlLaw::prioritized([harmonic_to("arm", "goal")]);
    let mut bound = BoundLaw::bind(law, &arm.resources()).unwrap();
    let step = bound.step(&arm, 0.01).unwrap();
    assert_eq!(step.state.to_string(), "-", "no occupancy");
    assert_eq!(step.commands[0].position, arm.q());
    arm.set_occupancy(occupancy);
    for outside in [
        Point3::new(5.0, 0.0, 0.3),
        // Deep inside the wall: no free cell near it.
        Point3::new(0.4, 0.0, 0.3),
    ] {
        arm.set_reference("goal", goal_signal(&outside)).unwrap();
        let step = bound.step(&arm, 0.01).unwrap();
        assert_eq!(step.state.to_string(), "-", "goal at {outside}");
        assert_eq!(step.commands[0].position, arm.q());
    }
    assert_eq!(bound.controllers()[0].plans(), 0);
    arm.set_reference("goal", goal_signal(&goal)).unwrap();
    assert_eq!(bound.step(&arm, 0.01).unwrap().state.to_string(), "0");
    assert_eq!(bound.controllers()[0].plans(), 1);
}

/// The harmonic potential's goal is a position: another type is refused at bind time, and the
/// enumeration offers the harmonic controller with each position reference as well as without.
#[test]
fn a_goal_reference_is_a_position() {
    let (mut arm, _, _, goal) = panda_over_a_wall();
    arm.set_reference("goal", goal_signal(&goal)).unwrap();
    let q = arm.q().to_vec();
    let joints_ty = arm.resources().get(&name("arm/joints")).unwrap().ty.clone();
    arm.set_reference("posture", crate::signal::Signal::new(joints_ty, q).unwrap())
        .unwrap();
    let set = arm.resources();
    let bad = ControlLaw::prioritized([harmonic_to("arm", "posture")]);
    let err = BoundLaw::bind(bad, &set).unwrap_err().to_string();
    assert!(err.contains("posture"), "{err}");
    let legal = set.legal_controllers(&[PotentialKind::Harmonic]);
    let refs: Vec<Option<String>> = legal
        .iter()
        .map(|c| c.reference.as_ref().map(|r| r.to_string()))
        .collect();
    assert_eq!(refs, [None, Some("goal".to_string())], "{legal:?}");
}

/// A harmonic controller rests only at its goal: held still away from it (phi constant, as
/// where a field is flat) it reads active, never converged; at the goal it converges.
#[test]
fn a_harmonic_controller_converges_only_at_its_goal() {
    let (mut arm, world, occupancy, goal) = panda_over_a_wall();
    arm.set_field(occupancy.plan(&[goal], &SolverConfig::default()).unwrap());
    let mut bound =
        BoundLaw::bind(ControlLaw::prioritized([harmonic("arm")]), &arm.resources()).unwrap();
    for _ in 0..200 {
        let step = bound.step(&arm, 0.01).unwrap();
        assert_eq!(
            step.state.to_string(),
            "0",
            "the arm never moves, phi never falls"
        );
    }
    let law = ControlLaw::prioritized([harmonic("arm")]);
    let (steps, _, _) = run_clear(&mut arm, law, &occupancy, &world, 0.03, 2000);
    assert!(steps < 2000, "converged at the goal");
    assert!((position(&arm) - goal).norm() < 1e-3);
}
