//! The Panda's hand reaches an object around an obstacle on a harmonic potential planned from a
//! parry3d collision world.
//!
//! The world: a table, a wall standing on it between the hand and a red ball, and the ball.
//! The obstacles are rasterized onto a 3D grid of 2 cm cells, inflated by a 4 cm margin for the
//! hand, and the harmonic potential toward the grasp point (10 cm above the ball's centre: the
//! `panda_hand` frame sits about that far behind the fingertips) is solved on it. Then a sequence
//! of two control laws runs in kinematic simulation, each with joint centring subject-to it
//! (strict projection):
//!
//! 1. `c(harmonic, arm/position, arm)` until quiescent: the hand descends the field over the wall
//!    and comes to rest at the centre of the goal's cell;
//! 2. `c(hooke, arm/position - goal/position, arm)` until quiescent: the last centimetre or so,
//!    from the cell's centre to the grasp point itself, in free space.
//!
//! Every 25 steps it prints the controllers' `phi`, the state and the hand's clearance. It
//! asserts that the hand ends within 1 mm of the grasp point and that no hand position along the
//! way was inside an (uninflated) obstacle, by parry's point distance after every step; it
//! prints the smallest clearance to each obstacle.
//!
//! Run: `cargo run --release --example plan_reach`

use anyhow::{Context, Result, ensure};
use cb_services::control::{ControlLaw, Projection};
use cb_services::harmonic::{GridFrame, SolverConfig};
use cb_services::math::{Isometry3, Point3, UnitVector3, Vector3};
use cb_services::world::{Body, Colour, World, ball, cuboid};
use cb_services::{
    BoundLaw, ChainPlant, ControllerSpec, PotentialKind, Predicate, ResourceName, RobotModel,
    Signal,
};

const START: [f64; 7] = [-0.7, 0.0, 0.0, -2.2, 0.0, 1.5, 0.7];
const BALL: [f64; 3] = [0.45, 0.3, 0.03];
/// The grasp point above the ball's centre.
const GRASP_HEIGHT: f64 = 0.1;
const CELL: f64 = 0.02;
const MARGIN: f64 = 0.04;
const DT: f64 = 0.01;
const TOLERANCE: f64 = 1e-3;

fn name(s: &str) -> Result<ResourceName> {
    ResourceName::new(s).context("resource name")
}

fn world() -> Result<World> {
    let mut world = World::new();
    world.add(Body::obstacle(
        "table",
        cuboid(Vector3::new(0.5, 0.6, 0.02))?,
        Isometry3::translation(0.45, 0.0, -0.02),
    )?)?;
    world.add(Body::obstacle(
        "wall",
        cuboid(Vector3::new(0.2, 0.025, 0.25))?,
        Isometry3::translation(0.42, 0.0, 0.25),
    )?)?;
    world.add(Body::object(
        "red_ball",
        ball(0.03)?,
        Isometry3::translation(BALL[0], BALL[1], BALL[2]),
        Colour::rgb(0.9, 0.05, 0.05)?,
    )?)?;
    Ok(world)
}

/// The smallest distance from `p` to an obstacle, and which.
fn clearance(world: &World, p: &Point3<f64>) -> Result<(f64, String)> {
    let (body, d) = world
        .nearest_obstacle(p)
        .context("the world has obstacles")?;
    Ok((d, body.name().to_string()))
}

struct Run {
    steps: usize,
    /// The hand's smallest distance to each obstacle, by name.
    closest: Vec<(String, f64)>,
}

/// Runs `law` until every controller is quiescent, checking the hand's clearance each step.
fn run(
    label: &str,
    plant: &mut ChainPlant,
    law: ControlLaw,
    world: &World,
    max: usize,
) -> Result<Run> {
    println!("{label}: {}", serde_json::to_string(&law.controllers)?);
    let mut bound = BoundLaw::bind(law, &plant.resources())?;
    let mut closest: Vec<(String, f64)> = world
        .obstacles()
        .map(|b| (b.name().to_string(), f64::INFINITY))
        .collect();
    for steps in 1..=max {
        let step = bound.step(plant, DT)?;
        plant.apply(&step)?;
        let hand = Point3::from(*plant.kinematics().position());
        let (d, nearest) = clearance(world, &hand)?;
        for ((_, c), body) in closest.iter_mut().zip(world.obstacles()) {
            *c = c.min(body.distance_to_point(&hand));
        }
        ensure!(
            d > 0.0,
            "step {steps}: the hand at {hand} is inside the {nearest}"
        );
        let done = step
            .controllers
            .iter()
            .all(|c| c.predicate == Predicate::Converged);
        if steps % 25 == 0 || done {
            let phis: Vec<String> = step
                .controllers
                .iter()
                .map(|c| c.phi.map_or("-".into(), |p| format!("{p:.4e}")))
                .collect();
            println!(
                "{steps:>5}  phi [{}]  state {}  hand ({:.3}, {:.3}, {:.3})  {:.3} m from the {nearest}",
                phis.join(", "),
                step.state,
                hand.x,
                hand.y,
                hand.z,
                d
            );
        }
        if done {
            return Ok(Run { steps, closest });
        }
    }
    anyhow::bail!("{label} did not quiesce in {max} steps")
}

fn main() -> Result<()> {
    let model = RobotModel::from_urdf_str(include_str!("../models/panda.urdf"))?;
    let mut plant = ChainPlant::new(model.chain("panda_hand")?, "arm", &START)?;
    let world = world()?;
    let ball = world
        .get("red_ball")
        .context("the ball")?
        .pose()
        .translation;
    let goal = Point3::new(ball.x, ball.y, ball.z + GRASP_HEIGHT);
    plant.set_reference("goal/position", Signal::position(&goal.coords)?)?;

    // Plan: the grid, its occupancy and the field.
    let frame = GridFrame::volume_covering(
        // Off the grasp point's grid: it does not sit on a cell centre.
        Point3::new(0.007, -0.553, -0.004),
        Point3::new(0.85, 0.55, 0.85),
        CELL,
    )?;
    let occupancy = world.occupancy(frame, MARGIN)?;
    let [nx, ny, nz] = frame.dims().shape();
    println!(
        "grid {nx} x {ny} x {nz} of {:.0} mm cells, {} occupied (margin {:.0} mm + half a diagonal {:.1} mm)",
        CELL * 1e3,
        occupancy.occupied_count(),
        MARGIN * 1e3,
        frame.half_diagonal() * 1e3
    );
    let field = occupancy.plan(&[goal], &SolverConfig::default())?;
    let stats = field.potential().stats();
    println!(
        "potential solved: usable gradient in {:.1}% of free cells, relative residual {:.1e} ({stats:?})",
        100.0 * field.potential().usable_fraction(),
        field.potential().relative_residual()
    );
    let start = Point3::from(*plant.kinematics().position());
    println!(
        "hand starts at ({:.3}, {:.3}, {:.3}), {:.3} m from the grasp point ({:.3}, {:.3}, {:.3})",
        start.x,
        start.y,
        start.z,
        (start - goal).norm(),
        goal.x,
        goal.y,
        goal.z
    );
    let straight = world.cast_ray(
        &start,
        &UnitVector3::new_normalize(goal - start),
        (goal - start).norm(),
    );
    if let Some(hit) = straight {
        println!(
            "the straight line to it meets the {} after {:.3} m",
            hit.body.name(),
            hit.distance
        );
    }
    plant.set_field(field);

    let centre = ControllerSpec {
        potential: PotentialKind::JointCentring,
        feedback: name("arm/joints")?,
        reference: None,
        effector: name("arm")?,
    };
    let descend = ControllerSpec {
        potential: PotentialKind::Harmonic,
        feedback: name("arm/position")?,
        reference: None,
        effector: name("arm")?,
    };
    let reach = ControllerSpec {
        potential: PotentialKind::Hooke,
        feedback: name("arm/position")?,
        reference: Some(name("goal/position")?),
        effector: name("arm")?,
    };
    let law = |superior: ControllerSpec| {
        let mut law = ControlLaw::prioritized([superior, centre.clone()]);
        law.projection = Projection::Task;
        law
    };

    let first = run("harmonic", &mut plant, law(descend), &world, 5000)?;
    let hand = Point3::from(*plant.kinematics().position());
    let went_over = (hand - goal).norm();
    println!(
        "harmonic phase quiescent after {} steps, {:.1} mm from the grasp point",
        first.steps,
        went_over * 1e3
    );
    let second = run("hooke", &mut plant, law(reach), &world, 5000)?;

    let hand = Point3::from(*plant.kinematics().position());
    let error = (hand - goal).norm();
    println!(
        "done after {} steps ({:.2} s simulated): the hand is {error:.1e} m from the grasp point",
        first.steps + second.steps,
        (first.steps + second.steps) as f64 * DT,
    );
    let mut closest = f64::INFINITY;
    for ((body, a), (_, b)) in first.closest.iter().zip(&second.closest) {
        println!("closest approach to the {body}: {:.1} mm", a.min(*b) * 1e3);
        closest = closest.min(a.min(*b));
    }
    ensure!(
        error < TOLERANCE,
        "the hand ended {error} m from the grasp point"
    );
    ensure!(closest > 0.0, "the hand entered an obstacle");
    println!(
        "ok: reached within {:.0} mm, never inside an obstacle",
        TOLERANCE * 1e3
    );
    Ok(())
}
