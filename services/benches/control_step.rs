//! The control step and the kinematics under it, measured side by side.
//!
//! - `composite_step`: one cycle of a three-objective law on the 7-DOF Panda — hand position
//!   (Hooke, through the arm Jacobian), hand orientation (Hooke) subject-to it, joint centring
//!   subject-to both — with the kinematics of the new configuration included (`with_kinematics`)
//!   and without (`law_only`), by `BoundLaw::step_into` (the per-cycle path, reusing its
//!   buffers) and by `BoundLaw::step` (a new `Step` each cycle); and a 14-DOF bimanual law of
//!   four objectives (both hands' positions, then both orientations) with both arms' kinematics.
//! - `fk_jacobian`: forward kinematics plus geometric Jacobian of the same chain, by our
//!   `Chain::compute` and by the `k` crate, in the same run; the Jacobian's time derivatives
//!   (`dJ/dq_i` for every joint) and the manipulability gradient.
//!
//! A counting allocator (`stats_alloc`) wraps the system one: before criterion runs, the program counts the
//! allocations of 1000 steps of each law after 10 of warm-up, and fails unless the per-cycle
//! path makes none. After criterion's own report it prints the medians and the ratio `ours / k`.
//! Run: `cargo bench --workspace --bench control_step`.

use std::alloc::System;
use std::hint::black_box;
use std::path::{Path, PathBuf};

use cb_services::control::{ControlLaw, EffectorState, JacobianView, Projection, Step};
use cb_services::kinematics::{Chain, Kinematics, ManipulabilityRows};
use cb_services::{
    BoundLaw, ChainPlant, ControllerSpec, Plant, PotentialKind, Resource, ResourceName,
    ResourceSet, RobotModel, Signal,
};
use criterion::Criterion;
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// Allocations per call of `f`, over 1000 calls after 10 of warm-up.
fn allocations_per_call(mut f: impl FnMut()) -> f64 {
    for _ in 0..10 {
        f();
    }
    let region = Region::new(GLOBAL);
    for _ in 0..1000 {
        f();
    }
    let change = region.change();
    (change.allocations + change.reallocations) as f64 / 1000.0
}

const Q: [f64; 7] = [0.3, -0.4, 0.2, -1.8, 0.1, 1.6, 0.5];
const GOAL: [f64; 7] = [-0.2, 0.3, -0.1, -2.1, 0.3, 2.0, -0.2];
const Q_LEFT: [f64; 7] = [-0.3, -0.2, -0.2, -1.6, -0.1, 1.4, -0.5];
const GOAL_LEFT: [f64; 7] = [0.2, 0.4, 0.1, -2.2, -0.3, 1.9, 0.2];

const PANDA: &str = include_str!("../../models/panda.urdf");

fn panda_path() -> String {
    format!("{}/../models/panda.urdf", env!("CARGO_MANIFEST_DIR"))
}

fn name(s: &str) -> ResourceName {
    ResourceName::new(s).expect("valid name")
}

fn hooke(feedback: &str, reference: &str, effector: &str) -> ControllerSpec {
    ControllerSpec {
        potential: PotentialKind::Hooke,
        feedback: name(feedback),
        reference: Some(name(reference)),
        effector: name(effector),
    }
}

fn panda_chain() -> Chain {
    let model = RobotModel::from_urdf_str(PANDA).expect("panda model");
    model.chain("panda_hand").expect("panda chain")
}

/// A Panda named `arm` at `q`, with references `prefix/position` and `prefix/orientation` at
/// the hand pose of `goal`.
fn panda(arm: &str, q: &[f64], goal: &[f64], prefix: &str) -> ChainPlant {
    let chain = panda_chain();
    let target = ChainPlant::new(chain.clone(), arm, goal).expect("goal plant");
    let target = target.kinematics();
    let mut plant = ChainPlant::new(chain, arm, q).expect("plant");
    plant
        .set_reference(
            &format!("{prefix}/position"),
            Signal::position(target.position()).expect("finite"),
        )
        .expect("reference");
    plant
        .set_reference(
            &format!("{prefix}/orientation"),
            Signal::orientation(&target.orientation()).expect("finite"),
        )
        .expect("reference");
    plant
}

/// Two Pandas, `left` and `right`, as one plant.
struct TwoArms {
    left: ChainPlant,
    right: ChainPlant,
}

impl TwoArms {
    fn resources(&self) -> ResourceSet {
        let mut set = ResourceSet::new();
        for arm in [&self.left, &self.right] {
            for r in arm.resources().resources() {
                set.add(Resource::new(r.name.clone(), r.role, r.ty.clone()))
                    .expect("distinct names");
            }
            let [effector, _, position, orientation] = arm.names();
            for sensor in [position, orientation] {
                set.declare_jacobian(sensor, effector).expect("declared");
            }
        }
        set
    }

    fn set_q(&mut self, left: &[f64], right: &[f64]) {
        self.left.set_q(left).expect("q");
        self.right.set_q(right).expect("q");
    }
}

impl Plant for TwoArms {
    fn signal(&self, name: &ResourceName) -> Option<&Signal> {
        self.left.signal(name).or_else(|| self.right.signal(name))
    }
    fn jacobian(&self, s: &ResourceName, e: &ResourceName) -> Option<JacobianView<'_>> {
        self.left
            .jacobian(s, e)
            .or_else(|| self.right.jacobian(s, e))
    }
    fn effector(&self, name: &ResourceName) -> Option<EffectorState<'_>> {
        self.left
            .effector(name)
            .or_else(|| self.right.effector(name))
    }
}

fn bench_step(c: &mut Criterion) {
    let mut plant = panda("arm", &Q, &GOAL, "goal");
    let mut law = ControlLaw::prioritized([
        hooke("arm/position", "goal/position", "arm"),
        hooke("arm/orientation", "goal/orientation", "arm"),
        ControllerSpec {
            potential: PotentialKind::JointCentring,
            feedback: name("arm/joints"),
            reference: None,
            effector: name("arm"),
        },
    ]);
    law.projection = Projection::Task;
    let mut bound = BoundLaw::bind(law, &plant.resources()).expect("law binds");

    let mut arms = TwoArms {
        left: panda("left", &Q_LEFT, &GOAL_LEFT, "goal_left"),
        right: panda("right", &Q, &GOAL, "goal_right"),
    };
    let mut both = ControlLaw::prioritized([
        hooke("right/position", "goal_right/position", "right"),
        hooke("left/position", "goal_left/position", "left"),
        hooke("right/orientation", "goal_right/orientation", "right"),
        hooke("left/orientation", "goal_left/orientation", "left"),
    ]);
    both.projection = Projection::Task;
    let mut bimanual = BoundLaw::bind(both, &arms.resources()).expect("bimanual law binds");
    assert_eq!(bimanual.motor_dim(), 14);

    let mut step = Step::default();
    let mut step2 = Step::default();
    let per_cycle = [
        (
            "composite_step/with_kinematics",
            allocations_per_call(|| {
                plant.set_q(&Q).expect("q");
                bound.step_into(&plant, 0.01, &mut step).expect("step");
            }),
        ),
        (
            "composite_step/bimanual_with_kinematics",
            allocations_per_call(|| {
                arms.set_q(&Q_LEFT, &Q);
                bimanual.step_into(&arms, 0.01, &mut step2).expect("step");
            }),
        ),
    ];
    let new_step = allocations_per_call(|| {
        bound.step(&plant, 0.01).expect("step");
    });
    println!("allocations per cycle after 10 cycles of warm-up (1000 cycles counted):");
    for (id, n) in per_cycle {
        println!("  {id:<42} {n}");
    }
    println!(
        "  {:<42} {new_step} (a new Step each cycle)",
        "BoundLaw::step"
    );
    assert!(
        per_cycle.iter().all(|(_, n)| *n == 0.0),
        "the per-cycle path allocates"
    );

    let mut group = c.benchmark_group("composite_step");
    group.bench_function("law_only", |b| {
        b.iter(|| bound.step_into(black_box(&plant), 0.01, &mut step))
    });
    group.bench_function("with_kinematics", |b| {
        b.iter(|| {
            plant.set_q(black_box(&Q)).expect("q");
            bound.step_into(&plant, 0.01, &mut step)
        })
    });
    group.bench_function("with_kinematics_new_step", |b| {
        b.iter(|| {
            plant.set_q(black_box(&Q)).expect("q");
            bound.step(&plant, 0.01)
        })
    });
    group.bench_function("bimanual_with_kinematics", |b| {
        b.iter(|| {
            arms.set_q(black_box(&Q_LEFT), black_box(&Q));
            bimanual.step_into(&arms, 0.01, &mut step2)
        })
    });
    group.finish();
}

fn bench_kinematics(c: &mut Criterion) {
    let chain = panda_chain();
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
    group.bench_function("derivatives", |b| {
        b.iter(|| chain.jacobian_derivatives(black_box(&kin)))
    });
    group.bench_function("manipulability_gradient", |b| {
        b.iter(|| {
            chain
                .manipulability(black_box(&Q), ManipulabilityRows::Position)
                .expect("manipulability")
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
        ("composite_step", "with_kinematics_new_step"),
        ("composite_step", "bimanual_with_kinematics"),
        ("fk_jacobian", "ours"),
        ("fk_jacobian", "k"),
        ("fk_jacobian", "derivatives"),
        ("fk_jacobian", "manipulability_gradient"),
    ] {
        match get(g, id) {
            Some(ns) => println!("  {g}/{id:<26} {ns:>10.1}"),
            None => println!("  {g}/{id:<26} (not run)"),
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
            "  composite step with kinematics = {:.2} us (target: at most 2 us)",
            step / 1000.0
        );
    }
    if let Some(step) = get("composite_step", "bimanual_with_kinematics") {
        println!(
            "  bimanual step with kinematics = {:.2} us (target: at most 5 us)",
            step / 1000.0
        );
    }
}
