//! The simulation step of Dexter with solid arms (`Model::dexter_solid_arms`) beside the
//! built-in Dexter's, whose links pass through the world, in the same run (issue 15, item 5: at
//! least 300x real time). Hooke's law on the right hand, each cycle two
//! steps, toward two goals: one in free space (the arms touch nothing: the cost of checking)
//! and one just above the table's far side (the forearm meets the table's edge and slides
//! along it: the cost of sliding). Only `Sim::step` is timed; each pair alternates five times
//! and the median is printed.
//!
//! Run: `cargo bench -p cb-sim --bench solid`.

use std::time::{Duration, Instant};

use cb_actors::Robot;
use cb_actors::law::Snapshot;
use cb_services::math::Vector3;
use cb_services::{BoundLaw, Resource, ResourceName, ResourceSet, Role, Signal, SignalType};
use cb_sim::{Model, Sim, SimConfig};

const CYCLES: usize = 600;

fn name(s: &str) -> ResourceName {
    ResourceName::new(s).expect("a resource name")
}

/// Seconds per simulation step over a 6 s reach toward `goal`.
fn per_step(model: &Model, goal: [f64; 3]) -> f64 {
    let mut sim = Sim::new(model, model.default_world(), SimConfig::default()).expect("builds");
    let all = sim.resources();
    let mut set = ResourceSet::new();
    for n in ["right_hand.position", "right_arm"] {
        set.add(all.get(&name(n)).expect("dexter has it").clone())
            .expect("new");
    }
    set.declare_jacobian(&name("right_hand.position"), &name("right_arm"))
        .expect("declared");
    set.add(Resource::new(
        name("goal"),
        Role::Reference,
        SignalType::Position,
    ))
    .expect("new");
    let law =
        cb_actors::syntax::parse("hooke(right_hand.position, goal, right_arm)").expect("parses");
    let mut law = BoundLaw::bind(law, &set).expect("binds");
    let goal = Signal::position(&Vector3::from(goal)).expect("finite");
    let dt = sim.config().dt * 2.0;
    let mut stepping = Duration::ZERO;
    for _ in 0..CYCLES {
        let mut snapshot = Snapshot::of_robot(&sim, &set);
        snapshot.insert_signal(name("goal"), goal.clone());
        for c in &law.step(&snapshot, dt).expect("steps").commands {
            sim.command(&c.effector, &c.position).expect("commands");
        }
        let t = Instant::now();
        sim.step(2);
        stepping += t.elapsed();
    }
    stepping.as_secs_f64() / (2 * CYCLES) as f64
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let dt = SimConfig::default().dt;
    let (plain, solid) = (Model::dexter(), Model::dexter_solid_arms());
    println!(
        "simulation step, Dexter (all sensors), median of 5 alternated runs of {CYCLES} cycles"
    );
    for (what, goal) in [
        ("free space ", [0.7, 0.0, 1.45]),
        ("table edge ", [0.75, -0.25, 0.715]),
    ] {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for _ in 0..5 {
            a.push(per_step(&plain, goal));
            b.push(per_step(&solid, goal));
        }
        let (a, b) = (median(a), median(b));
        println!(
            "  {what}: no solid links {:6.1} us ({:4.0}x real time)   solid arms {:6.1} us ({:4.0}x real time)   solid / not {:.2}",
            a * 1e6,
            dt / a,
            b * 1e6,
            dt / b,
            b / a
        );
    }
}
