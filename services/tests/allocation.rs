//! A control step allocates nothing once its buffers are sized: a counting global allocator
//! (`stats_alloc`) around the system one, and a count, not a timing.
//!
//! One test in this binary, so nothing else allocates while it counts.

use std::alloc::System;

use cb_services::control::{ControlLaw, Step};
use cb_services::{
    BoundLaw, ChainPlant, ControllerSpec, PotentialKind, ResourceName, RobotModel, Signal,
};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

fn name(s: &str) -> ResourceName {
    ResourceName::new(s).unwrap()
}

fn hooke(feedback: &str, reference: &str) -> ControllerSpec {
    ControllerSpec {
        potential: PotentialKind::Hooke,
        feedback: name(feedback),
        reference: Some(name(reference)),
        effector: name("arm"),
    }
}

#[test]
fn a_reach_orient_and_centre_law_allocates_nothing_per_cycle_after_warm_up() {
    let model = RobotModel::from_urdf_str(include_str!("../../models/panda.urdf")).unwrap();
    let chain = model.chain("panda_hand").unwrap();
    let goal = [-0.2, 0.3, -0.1, -2.1, 0.3, 2.0, -0.2];
    let goal = ChainPlant::new(chain.clone(), "arm", &goal).unwrap();
    let (position, orientation) = (
        Signal::position(goal.kinematics().position()).unwrap(),
        Signal::orientation(&goal.kinematics().orientation()).unwrap(),
    );
    let start = [0.3, -0.4, 0.2, -1.8, 0.1, 1.6, 0.5];
    let mut plant = ChainPlant::new(chain, "arm", &start).unwrap();
    plant.set_reference("goal/position", position).unwrap();
    plant
        .set_reference("goal/orientation", orientation)
        .unwrap();
    let law = ControlLaw::prioritized([
        hooke("arm/position", "goal/position"),
        hooke("arm/orientation", "goal/orientation"),
        ControllerSpec {
            potential: PotentialKind::JointCentring,
            feedback: name("arm/joints"),
            reference: None,
            effector: name("arm"),
        },
    ]);
    let mut bound = BoundLaw::bind(law, &plant.resources()).unwrap();
    let mut step = Step::default();
    let cycle = |bound: &mut BoundLaw, plant: &mut ChainPlant, step: &mut Step| {
        bound.step_into(plant, 0.01, step).unwrap();
        plant.apply(step).unwrap();
    };
    for _ in 0..5 {
        cycle(&mut bound, &mut plant, &mut step);
    }
    let region = Region::new(GLOBAL);
    // The arm moves all the while (its kinematics are computed again each cycle).
    for _ in 0..300 {
        cycle(&mut bound, &mut plant, &mut step);
    }
    let change = region.change();
    assert_eq!(
        (change.allocations, change.reallocations),
        (0, 0),
        "allocations and reallocations in 300 cycles"
    );
    let moved = plant
        .q()
        .iter()
        .zip(start)
        .any(|(q, s)| (q - s).abs() > 0.1);
    assert!(moved, "the arm moved: {:?}", plant.q());
}
