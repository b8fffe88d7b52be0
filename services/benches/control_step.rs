//! The control step and the kinematics under it, measured side by side.
//!
//! - `composite_step`: one cycle of a three-objective law on the 7-DOF Panda — hand position
//!   (Hooke, through the arm Jacobian), hand orientation (Hooke) subject-to it, joint centring
//!   subject-to both — with the kinematics of the new configuration included (`with_kinematics`)
//!   and without (`law_only`).
//! - `fk_jacobian`: forward kinematics plus geometric Jacobian of the same chain, by our
//!   `Chain::compute` and by the `k` crate, in the same run.
//!
//! After criterion's own report it prints the medians and the ratio `ours / k`.
//! Run: `cargo bench -p cb-services --bench control_step`.

use std::hint::black_box;
use std::path::{Path, PathBuf};

use cb_services::control::{ControlLaw, Projection};
use cb_services::kinematics::Kinematics;
use cb_services::{
    BoundLaw, ChainPlant, ControllerSpec, PotentialKind, ResourceName, RobotModel, Signal,
};
use criterion::Criterion;

const Q: [f64; 7] = [0.3, -0.4, 0.2, -1.8, 0.1, 1.6, 0.5];
const GOAL: [f64; 7] = [-0.2, 0.3, -0.1, -2.1, 0.3, 2.0, -0.2];

const PANDA: &str = include_str!("../../models/panda.urdf");

fn panda_path() -> String {
    format!("{}/../models/panda.urdf", env!("CARGO_MANIFEST_DIR"))
}

fn name(s: &str) -> ResourceName {
    ResourceName::new(s).expect("valid name")
}

fn hooke(feedback: &str, reference: &str) -> ControllerSpec {
    ControllerSpec {
        potential: PotentialKind::Hooke,
        feedback: name(feedback),
        reference: Some(name(reference)),
        effector: name("arm"),
    }
}

fn bench_step(c: &mut Criterion) {
    let model = RobotModel::from_urdf_str(PANDA).expect("panda model");
    let chain = model.chain("panda_hand").expect("panda chain");
    let goal = ChainPlant::new(chain.clone(), "arm", &GOAL).expect("goal plant");
    let mut plant = ChainPlant::new(chain, "arm", &Q).expect("plant");
    let target = goal.kinematics();
    plant
        .set_reference(
            "goal/position",
            Signal::position(target.position()).expect("finite"),
        )
        .expect("reference");
    plant
        .set_reference(
            "goal/orientation",
            Signal::orientation(&target.orientation()).expect("finite"),
        )
        .expect("reference");
    let mut law = ControlLaw::prioritized([
        hooke("arm/position", "goal/position"),
        hooke("arm/orientation", "goal/orientation"),
        ControllerSpec {
            potential: PotentialKind::JointCentring,
            feedback: name("arm/joints"),
            reference: None,
            effector: name("arm"),
        },
    ]);
    law.projection = Projection::Task;
    let mut bound = BoundLaw::bind(law, &plant.resources()).expect("law binds");

    let mut group = c.benchmark_group("composite_step");
    group.bench_function("law_only", |b| {
        b.iter(|| bound.step(black_box(&plant), 0.01).expect("step"))
    });
    group.bench_function("with_kinematics", |b| {
        b.iter(|| {
            plant.set_q(black_box(&Q)).expect("q");
            bound.step(&plant, 0.01).expect("step")
        })
    });
    group.finish();
}

fn bench_kinematics(c: &mut Criterion) {
    let model = RobotModel::from_urdf_str(PANDA).expect("panda model");
    let chain = model.chain("panda_hand").expect("panda chain");
    let mut kin = Kinematics::new(chain.dof());

    let k_chain = k::Chain::<f64>::from_urdf_file(panda_path()).expect("k loads the panda");
    let serial = k::SerialChain::from_end(k_chain.find_link("panda_hand").expect("tip in k"));
    serial.set_joint_positions(&Q).expect("k positions");
    chain.compute(&Q, &mut kin).expect("fk");
    let kj = k::jacobian(&serial);
    for r in 0..6 {
        for col in 0..7 {
            assert!(
                (kj[(r, col)] - kin.jacobian()[(r, col)]).abs() < 1e-9,
                "the two agree before they race"
            );
        }
    }

    let mut group = c.benchmark_group("fk_jacobian");
    group.bench_function("ours", |b| {
        b.iter(|| chain.compute(black_box(&Q), &mut kin).expect("fk"))
    });
    group.bench_function("k", |b| {
        b.iter(|| {
            serial.set_joint_positions_unchecked(black_box(&Q));
            k::jacobian(&serial)
        })
    });
    group.finish();
}

fn median_ns(dir: &Path, group: &str, id: &str) -> Option<f64> {
    let text = std::fs::read_to_string(dir.join(group).join(id).join("new/estimates.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["median"]["point_estimate"].as_f64()
}

fn main() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/criterion");
    let mut c = Criterion::default()
        .output_directory(&dir)
        .configure_from_args();
    bench_step(&mut c);
    bench_kinematics(&mut c);
    c.final_summary();

    let get = |g: &str, id: &str| median_ns(&dir, g, id);
    println!("\nmedians (ns):");
    for (g, id) in [
        ("composite_step", "law_only"),
        ("composite_step", "with_kinematics"),
        ("fk_jacobian", "ours"),
        ("fk_jacobian", "k"),
    ] {
        match get(g, id) {
            Some(ns) => println!("  {g}/{id:<16} {ns:>10.1}"),
            None => println!("  {g}/{id:<16} (not run)"),
        }
    }
    if let (Some(ours), Some(k)) = (get("fk_jacobian", "ours"), get("fk_jacobian", "k")) {
        println!(
            "  fk_jacobian ours / k = {:.3} (target: at most 1)",
            ours / k
        );
    }
    if let Some(step) = get("composite_step", "with_kinematics") {
        println!(
            "  composite step with kinematics = {:.2} us (target: at most 5 us)",
            step / 1000.0
        );
    }
}
