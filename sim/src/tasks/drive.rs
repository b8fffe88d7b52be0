//! uBot-5 fetches a ball beyond its arm's reach by control laws alone (issue 15, item 4's first
//! part; `cb demo` shows it): the ball lies on the far table past the low box; the harmonic
//! potential on the base's position, planned over the floor's grid toward the ball the depth
//! camera sees (the head tracking it meanwhile), drives the base round the obstacles to beside
//! the far table, and then Hooke's law on the hand's position, with joint centring subject to
//! it, reaches the ball. On the direct path, deterministic.

use cb_actors::law::Snapshot;
use cb_actors::{Robot, syntax};
use cb_services::math::{Isometry3, Point3, Vector3};
use cb_services::signal::HeadingFrame;
use cb_services::{
    BoundLaw, ControlLaw, PotentialKind, Predicate, Resource, ResourceName, ResourceSet, Role,
    Signal, SignalType,
};

use super::STEPS_PER_CYCLE;
use crate::model::Model;
use crate::sim::{Sim, SimConfig, SimError};

/// Why the fetch could not run (the built-in robot and laws make none of these happen; a test
/// runs it).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FetchError {
    #[error(transparent)]
    World(#[from] cb_services::world::WorldError),
    #[error(transparent)]
    Sim(#[from] Box<SimError>),
    #[error(transparent)]
    Type(#[from] Box<cb_services::resource::TypeError>),
    #[error(transparent)]
    Law(#[from] Box<cb_services::control::LawError>),
    #[error(transparent)]
    Step(#[from] cb_services::control::StepError),
    #[error(transparent)]
    Command(#[from] cb_actors::robot::CommandError),
    #[error(transparent)]
    Signal(#[from] cb_services::signal::SignalError),
}

/// Where the ball lies: on the far table, about 1.55 m from the base.
pub const BALL: [f64; 3] = [1.55, -0.1, 0.335];
/// The drive: the base descends the floor's harmonic field toward the ball the depth camera
/// sees, subject to the head keeping it centred.
pub const DRIVE: &str =
    "harmonic(base.position, depth.red, base) <| hooke(camera.red, centre, head)";
/// The reach, once the base has stopped.
pub const REACH: &str = "joint_centring(right_arm.joints, right_arm) <| hooke(right_hand.position, depth.red, right_arm)";
/// Simulated seconds each law may run.
const LIMIT: f64 = 40.0;

/// What the drive and the reach did.
#[derive(Clone, Debug, PartialEq)]
pub struct Fetch {
    /// How far the base went (its path's length, metres) and in how long (simulated seconds).
    pub path: f64,
    pub seconds: f64,
    /// The nearest the base's centre came to an obstacle, horizontally (its footprint's radius
    /// is the floor grid's margin).
    pub clearance: f64,
    /// How far the base stopped from the ball, horizontally, and how far the hand ended from it.
    pub apart: f64,
    pub miss: f64,
    /// Whether both laws converged.
    pub converged: bool,
}

/// Drives uBot-5 to the ball on the far table and reaches it (see the module documentation).
pub fn fetch() -> Result<Fetch, FetchError> {
    let model = Model::ubot5();
    let mut world = model.default_world();
    let [x, y, z] = BALL;
    world.set_pose("red_ball", Isometry3::translation(x, y, z))?;
    let obstacles: Vec<_> = world.obstacles().cloned().collect();
    let mut sim = Sim::new(&model, world, SimConfig::default()).map_err(Box::new)?;
    let centre = ResourceName::new("centre").expect("a resource name");
    let heading = SignalType::Heading {
        frame: HeadingFrame::ImagePlane,
    };
    let mut resources = sim.resources();
    resources
        .add(Resource::new(
            centre.clone(),
            Role::Reference,
            heading.clone(),
        ))
        .map_err(Box::new)?;
    let centred = Signal::new(heading, vec![0.0, 0.0])?;
    let base = |sim: &Sim| point(sim, "base.position");
    let start = base(&sim).unwrap_or_else(Point3::origin);
    let (mut path, mut clearance, mut last) = (0.0, f64::INFINITY, start);
    let t0 = sim.time();
    let drove = run(&mut sim, DRIVE, &resources, &centre, &centred, |sim| {
        let Some(p) = base(sim) else { return };
        path += (p - last).xy().norm();
        last = p;
        for o in &obstacles {
            // The footprint's distance on the floor's plane, whatever the body's height.
            let at = Point3::new(p.x, p.y, o.pose().translation.vector.z);
            clearance = clearance.min(o.distance_to_point(&at));
        }
    })?;
    let seconds = sim.time() - t0;
    let ball = Point3::new(x, y, z);
    let apart = base(&sim).map_or(f64::INFINITY, |p| (p - ball).xy().norm());
    let reached = run(&mut sim, REACH, &resources, &centre, &centred, |_| {})?;
    let miss = point(&sim, "right_hand.position").map_or(f64::INFINITY, |p| (p - ball).norm());
    Ok(Fetch {
        path,
        seconds,
        clearance,
        apart,
        miss,
        converged: drove && reached,
    })
}

fn point(sim: &Sim, sensor: &str) -> Option<Point3<f64>> {
    let v = sim.reading(sensor)?.value.as_ref()?.values().to_vec();
    Some(Point3::from(Vector3::new(v[0], v[1], v[2])))
}

/// Steps `text` on `sim` until every controller has converged (the harmonic one near its goal,
/// as its field flattens in cul-de-sacs) or [`LIMIT`]; `watch` sees the robot after each cycle.
/// Whether it converged.
fn run(
    sim: &mut Sim,
    text: &str,
    resources: &ResourceSet,
    centre: &ResourceName,
    centred: &Signal,
    mut watch: impl FnMut(&Sim),
) -> Result<bool, FetchError> {
    let law: ControlLaw = syntax::parse(text).expect("the fetch's laws parse");
    let mut bound = BoundLaw::bind(law, resources).map_err(Box::new)?;
    let dt = sim.config().dt * STEPS_PER_CYCLE as f64;
    let t0 = sim.time();
    let mut snapshot = Snapshot::default();
    while sim.time() - t0 < LIMIT {
        snapshot.read_robot(&*sim, resources);
        snapshot.set_signal(centre, centred);
        let step = bound.step(&snapshot, dt)?;
        for c in &step.commands {
            sim.command(&c.effector, &c.position)?;
        }
        sim.step(STEPS_PER_CYCLE);
        watch(sim);
        let near = step.controllers.iter().all(|c| {
            c.predicate == Predicate::Converged
                && (c.controller.potential != PotentialKind::Harmonic
                    || c.phi.is_some_and(|p| p < 0.1))
        });
        if near {
            return Ok(true);
        }
    }
    Ok(false)
}

#[cfg(test)]
mod tests {
    /// The base goes round the near table and the box (a path well over the straight 1.3 m),
    /// its footprint clear of every obstacle, stops beside the far table within arm's length
    /// of the ball, and the hand then reaches it.
    #[test]
    fn ubot5_fetches_a_ball_beyond_its_reach() {
        let f = super::fetch().unwrap();
        assert!(f.converged, "{f:?}");
        assert!(f.path > 2.0, "{f:?}");
        assert!(f.clearance >= 0.18, "{f:?}");
        assert!(f.apart < 0.4, "{f:?}");
        assert!(f.miss < 0.01, "{f:?}");
        assert_eq!(super::fetch().unwrap(), f, "deterministic");
    }
}
