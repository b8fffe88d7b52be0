//! A 7-DOF reach with joint centring subject-to it, in pure kinematic simulation.
//!
//! The Panda arm starts folded; the law `c(joint_centring, arm/joints, arm) ◁ c(hooke,
//! arm/position - goal/position, arm)` runs until both controllers are quiescent (state `11`).
//! Each step prints `phi`, `phidot` and the predicate of both controllers. The example asserts
//! that the hand ends within 1 mm of the goal and that the arm ends better centred than it
//! started.
//!
//! Run: `cargo run --release --example panda_reach`

use anyhow::{Context, Result, ensure};
use cb_services::control::{ControlLaw, Projection};
use cb_services::math::Vector3;
use cb_services::potential::joint_centring;
use cb_services::{
    BoundLaw, ChainPlant, ControllerSpec, PotentialKind, Predicate, ResourceName, RobotModel,
    Signal,
};

const START: [f64; 7] = [0.0, -0.6, 0.0, -2.6, 0.0, 2.0, 0.8];
const GOAL: [f64; 3] = [0.45, 0.3, 0.35];
const DT: f64 = 0.01;

fn name(s: &str) -> Result<ResourceName> {
    ResourceName::new(s).context("resource name")
}

fn main() -> Result<()> {
    let model = RobotModel::from_urdf_str(include_str!("../models/panda.urdf"))?;
    let chain = model.chain("panda_hand")?;
    let mut plant = ChainPlant::new(chain, "arm", &START)?;
    let goal = Vector3::from(GOAL);
    plant.set_reference("goal/position", Signal::position(&goal)?)?;

    let reach = ControllerSpec {
        potential: PotentialKind::Hooke,
        feedback: name("arm/position")?,
        reference: Some(name("goal/position")?),
        effector: name("arm")?,
    };
    let centre = ControllerSpec {
        potential: PotentialKind::JointCentring,
        feedback: name("arm/joints")?,
        reference: None,
        effector: name("arm")?,
    };
    let mut law = ControlLaw::prioritized([reach, centre]);
    law.projection = Projection::Task;
    println!("law (JSON): {}", serde_json::to_string(&law)?);
    let mut bound = BoundLaw::bind(law, &plant.resources())?;

    let ranges = plant.chain().ranges();
    let centring_start = joint_centring(plant.q(), &ranges)?.phi;
    println!(
        "{:>5}  {:>12} {:>12} {:>2}   {:>12} {:>12} {:>2}  state",
        "step", "phi reach", "phidot", "p", "phi centre", "phidot", "p"
    );
    let mut steps = 0;
    loop {
        let step = bound.step(&plant, DT)?;
        plant.apply(&step)?;
        steps += 1;
        let [r, c] = &step.controllers[..] else {
            unreachable!("the law has two controllers")
        };
        println!(
            "{steps:>5}  {:>12.4e} {:>12.4e} {:>2}   {:>12.4e} {:>12.4e} {:>2}  {}",
            r.phi.unwrap_or(f64::NAN),
            r.phidot,
            r.predicate,
            c.phi.unwrap_or(f64::NAN),
            c.phidot,
            c.predicate,
            step.state
        );
        if step
            .controllers
            .iter()
            .all(|c| c.predicate == Predicate::Converged)
        {
            break;
        }
        ensure!(steps < 5000, "the law did not quiesce in {steps} steps");
    }

    let error = (plant.kinematics().position() - goal).norm();
    let centring_end = joint_centring(plant.q(), &ranges)?.phi;
    println!(
        "quiescent after {steps} steps ({:.2} s simulated)",
        steps as f64 * DT
    );
    println!("hand is {:.4} mm from the goal", error * 1e3);
    println!("joint centring potential {centring_start:.4} -> {centring_end:.4}");
    ensure!(error < 1e-3, "the hand ended {error} m from the goal");
    ensure!(
        centring_end < centring_start,
        "joint centring did not improve"
    );
    println!("ok: reached within 1 mm with the arm better centred");
    Ok(())
}
