//! Learning episodes per second on both paths, in the same run: SEARCHTRACK and REACHGRAB
//! (with the SEARCHTRACK just learned as one of its actions) learned on simulated Dexter
//!
//! - directly: each law stepped on the simulation by function calls (the oracle);
//! - as actor trees: the robot served on a node in lockstep, each episode a supervisor tree
//!   that starts a law supervisor (with its controllers' actors) for each action and tears it
//!   down when the action ends.
//!
//! Both paths learn from the same seeds and must end with the same table, bit for bit (the
//! program checks it); it prints episodes, actions and simulation steps per wall second for
//! each, and the actor-tree path's speed as a fraction of the direct path's.
//!
//! Run: `cargo bench -p cb-sim --bench episodes` (`-- --episodes N` to change the count).

use std::time::Instant;

use cb_actors::assembler::{Environment, Task, learn_episode};
use cb_actors::memory::{MemoryError, Schema};
use cb_services::learn::{LearnConfig, Learner, Table};
use cb_sim::tasks::{self, Placement, SchemaEnv};
use cb_sim::{Model, SimConfig};

/// Rates of one learning run.
struct Rate {
    episodes: f64,
    actions: f64,
    steps: f64,
    real_time: f64,
}

fn learn(env: &mut SchemaEnv, task: &Task, episodes: u64) -> (Table, Rate) {
    let mut learner = Learner::new(env.actions(), LearnConfig::default(), 0).expect("valid");
    let before = env.total_steps();
    let mut actions = 0;
    let t = Instant::now();
    for k in 0..episodes {
        actions += learn_episode(env, &mut learner, task, k)
            .expect("episodes run")
            .actions;
    }
    let wall = t.elapsed().as_secs_f64();
    let steps = (env.total_steps() - before) as f64;
    let rate = Rate {
        episodes: episodes as f64 / wall,
        actions: actions as f64 / wall,
        steps: steps / wall,
        real_time: steps * SimConfig::default().dt / wall,
    };
    (learner.into_table(), rate)
}

/// Learns `schema` on both paths; the direct path's environment and table.
fn both(
    label: &str,
    schema: &Schema,
    lookup: &dyn Fn(&str) -> Result<Schema, MemoryError>,
    placement: Placement,
    task: &Task,
    episodes: u64,
) -> (SchemaEnv, Table) {
    let mut direct =
        SchemaEnv::new(&Model::dexter(), schema, lookup, placement).expect("dexter binds");
    let (table, d) = learn(&mut direct, task, episodes);
    let socket = std::env::temp_dir().join(format!(
        "cb-bench-episodes-{}-{label}.sock",
        std::process::id()
    ));
    let _ = std::fs::remove_file(&socket);
    let link = format!("unixsock-stream/{}", socket.display());
    let mut actors = SchemaEnv::with_actors(&Model::dexter(), schema, lookup, placement, &link)
        .expect("the actor-tree path starts");
    let (same, a) = learn(&mut actors, task, episodes);
    assert_eq!(
        same, table,
        "{label}: both paths learn the same table, bit for bit"
    );
    drop(actors);
    let _ = std::fs::remove_file(&socket);
    for (path, r) in [("direct     ", &d), ("actor trees", &a)] {
        println!(
            "  {label} {path}: {:7.1} episodes/s, {:7.0} actions/s, {:8.0} simulation steps/s \
             ({:.0}x real time)",
            r.episodes, r.actions, r.steps, r.real_time
        );
    }
    println!(
        "  {label} actor trees / direct: {:.2}x the episodes per second (same {episodes} episodes, same table)",
        a.episodes / d.episodes
    );
    (direct, table)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let episodes = args
        .iter()
        .position(|a| a == "--episodes")
        .and_then(|i| args.get(i + 1)?.parse().ok())
        .unwrap_or(100u64);
    println!("learning episodes per second, direct and as actor trees ({episodes} episodes each)");
    let none = |n: &str| Err(MemoryError::Missing(n.to_string()));
    let searchtrack =
        tasks::searchtrack_schema(&Model::dexter(), "left_camera").expect("dexter has it");
    let (env, table) = both(
        "SEARCHTRACK",
        &searchtrack,
        &none,
        Model::dexter().placement(false).unwrap(),
        &tasks::searchtrack_task(),
        episodes,
    );
    let learned = Schema {
        table,
        ..env.with_memory(&searchtrack)
    };
    let reachgrab = tasks::reachgrab_schema(2).expect("dexter builds");
    both(
        "REACHGRAB  ",
        &reachgrab,
        &|_| Ok(learned.clone()),
        Model::dexter().placement(true).unwrap(),
        &tasks::reachgrab_task(),
        (episodes / 4).max(1),
    );
}
