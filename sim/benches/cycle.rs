//! The control cycle, sensor -> control law -> effector, three ways on simulated Dexter running
//! the reach law (`joint_centring <| hooke(hand, stereo.red, arm)`, 7 DOF):
//!
//! 1. direct: read the robot, step the bound law, command the robot — function calls only;
//! 2. actors, one process: the law runner gathers every sensor and effector service through the
//!    node (same-process fast path), steps, and commands the effector service;
//! 3. actors, two processes: the same runner against the simulator served by a child process
//!    over Zenoh (unix socket).
//!
//! Each cycle is timed on its own; the program prints the rate, p50 and p99, and the ratios
//! against the direct call measured in the same run. The simulator steps between cycles
//! (lockstep in 1 and 2; in 3 the child runs it ten times faster than real time, as `cb sim`
//! does, and only cycles that found the robot's clock advanced are counted) and is not timed in 1
//! and 2.
//!
//! Then the learner: SEARCHTRACK learning episodes on Dexter in one process, as episodes and
//! simulation steps per wall second and simulated time against wall time.
//!
//! Run: `cargo bench -p cb-sim --bench cycle`

use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use cb_actors::contract::ServiceKind;
use cb_actors::law::Snapshot;
use cb_actors::{Cycle, LawConfig, LawRunner, Robot, syntax};
use cb_runtime::node::{Filter, Node, NodeConfig};
use cb_services::BoundLaw;
use cb_services::ResourceName;
use cb_sim::{Pace, RobotKind, Sim, SimConfig, SimHost};
use cb_testkit::{ChildGuard, block_on, socket};

const CYCLES: usize = 3000;
const LOCAL: &str = "joint_centring(right_arm.joints, right_arm) \
                     <| hooke(right_hand.position, stereo.red, right_arm)";

fn law_on(node: &str) -> String {
    format!(
        "joint_centring({node}/right_arm.joints, {node}/right_arm) \
         <| hooke({node}/right_hand.position, {node}/stereo.red, {node}/right_arm)"
    )
}

fn dexter() -> Sim {
    let mut sim = Sim::new(
        RobotKind::Dexter,
        RobotKind::Dexter.default_world(),
        SimConfig::default(),
    )
    .expect("dexter builds");
    sim.place("head", &[-0.35, 0.95]).expect("the head moves");
    sim
}

/// Keeps the arm moving: the ball hops between two places every 200 cycles, so the law never
/// rests on a converged posture.
fn hop(sim: &mut Sim, i: usize) {
    if i.is_multiple_of(200) {
        let y = if (i / 200).is_multiple_of(2) {
            -0.22
        } else {
            -0.12
        };
        let pose = cb_services::math::Isometry3::translation(0.58, y, 0.74);
        sim.world_mut()
            .set_pose("red_ball", pose)
            .expect("the ball exists");
    }
}

struct Figures {
    name: &'static str,
    times: Vec<f64>,
}

impl Figures {
    fn quantile(&self, q: f64) -> f64 {
        let mut t = self.times.clone();
        t.sort_by(f64::total_cmp);
        t[((t.len() - 1) as f64 * q).round() as usize]
    }
    fn mean(&self) -> f64 {
        self.times.iter().sum::<f64>() / self.times.len() as f64
    }
    fn print(&self, baseline: Option<&Figures>) {
        let (p50, p99, mean) = (self.quantile(0.5), self.quantile(0.99), self.mean());
        let ratio = baseline.map_or(String::new(), |b| {
            format!("  ({:.1}x direct at p50)", p50 / b.quantile(0.5))
        });
        println!(
            "{:<28} {:>9.0} cycles/s   p50 {:>8.1} us   p99 {:>8.1} us   jitter p99-p50 {:>8.1} us{ratio}",
            self.name,
            1.0 / mean,
            p50 * 1e6,
            p99 * 1e6,
            (p99 - p50) * 1e6
        );
    }
}

fn direct() -> Figures {
    let mut sim = dexter();
    let resources = sim.resources();
    let mut law = BoundLaw::bind(syntax::parse(LOCAL).unwrap(), &resources).unwrap();
    let effector = ResourceName::new("right_arm").unwrap();
    let mut times = Vec::with_capacity(CYCLES);
    let mut stepping = Duration::ZERO;
    for i in 0..CYCLES {
        hop(&mut sim, i);
        let t = Instant::now();
        let snapshot = Snapshot::of_robot(&sim, &resources);
        let step = law.step(&snapshot, 0.01).unwrap();
        for c in &step.commands {
            if c.effector == effector {
                sim.command(&c.effector, &c.position).unwrap();
            }
        }
        times.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        sim.step(2);
        stepping += t.elapsed();
    }
    let per_step = stepping.as_secs_f64() / (2 * CYCLES) as f64;
    println!(
        "simulation step (Dexter, all sensors): {:.1} us, {:.0} simulated seconds per wall second",
        per_step * 1e6,
        sim.config().dt / per_step
    );
    Figures {
        name: "direct function calls",
        times,
    }
}

fn in_process() -> Figures {
    let node = Arc::new(Node::start(&NodeConfig::new("dexter", &[&socket("local")], &[])).unwrap());
    let host = SimHost::start(&node, dexter(), Pace::Lockstep).unwrap();
    let law = syntax::parse(&law_on("dexter")).unwrap();
    let times = block_on(async {
        let mut runner = LawRunner::bind(Arc::clone(&node), law, LawConfig::default())
            .await
            .unwrap();
        let mut times = Vec::with_capacity(CYCLES);
        for i in 0..CYCLES {
            host.with(|s| hop(s, i));
            let t = Instant::now();
            let cycle = runner.cycle().await;
            times.push(t.elapsed().as_secs_f64());
            assert!(matches!(cycle, Cycle::Stepped(_)), "{cycle:?}");
            host.step(2);
        }
        times
    });
    Figures {
        name: "actors, one process",
        times,
    }
}

fn across_processes() -> Figures {
    let link = socket("remote");
    let _guard = ChildGuard::spawn(
        Command::new(std::env::current_exe().unwrap())
            .args(["--serve", &link])
            .stdout(Stdio::null()),
    )
    .expect("the simulator process starts");
    let node = Arc::new(Node::start(&NodeConfig::new("bench", &[], &[&link])).unwrap());
    let law = syntax::parse(&law_on("remote")).unwrap();
    let times = block_on(async {
        let filter = Filter {
            kind: Some(ServiceKind::Effector.to_string()),
            ..Filter::default()
        };
        let start = Instant::now();
        while node.lookup(&filter).await.unwrap().is_empty() {
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "the simulator did not come up"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let mut runner = LawRunner::bind(Arc::clone(&node), law, LawConfig::default())
            .await
            .unwrap();
        let mut times = Vec::with_capacity(CYCLES);
        while times.len() < CYCLES {
            let t = Instant::now();
            let cycle = runner.cycle().await;
            let dt = t.elapsed().as_secs_f64();
            if matches!(cycle, Cycle::Stepped(_)) {
                times.push(dt);
            }
        }
        times
    });
    Figures {
        name: "actors, two processes",
        times,
    }
}

/// The child: Dexter served as node `remote`, ten times faster than real time (as `cb sim`).
fn serve(link: &str) {
    let node = Node::start(&NodeConfig::new("remote", &[link], &[])).unwrap();
    let _host = SimHost::start(&node, dexter(), Pace::FAST).unwrap();
    std::thread::sleep(Duration::from_secs(600));
}

fn learning() {
    use cb_actors::assembler::{Environment, learn_episode};
    use cb_services::learn::{LearnConfig, Learner};
    use cb_sim::tasks::{self, Placement, SchemaEnv};
    let searchtrack = tasks::searchtrack_schema(RobotKind::Dexter, "left_camera");
    let mut env = SchemaEnv::new(
        RobotKind::Dexter,
        &searchtrack,
        &|n| Err(cb_actors::memory::MemoryError::Missing(n.to_string())),
        Placement::DEXTER_TABLE,
    )
    .expect("dexter builds");
    let run = |env: &mut SchemaEnv, task: &cb_actors::assembler::Task, label: &str, episodes| {
        let mut learner =
            Learner::new(env.actions(), LearnConfig::default(), 0).expect("valid settings");
        let before = env.total_steps();
        let mut actions = 0;
        let t = Instant::now();
        for k in 0..episodes {
            actions += learn_episode(env, &mut learner, task, k)
                .expect("episodes run")
                .actions;
        }
        let wall = t.elapsed().as_secs_f64();
        let steps = env.total_steps() - before;
        let simulated = steps as f64 * SimConfig::default().dt;
        println!(
            "{label} learning: {:.0} episodes/s, {:.0} actions/s, {:.0} simulation steps/s, \
             {simulated:.0} s simulated in {wall:.2} s wall ({:.0}x real time)",
            episodes as f64 / wall,
            actions as f64 / wall,
            steps as f64 / wall,
            simulated / wall
        );
        learner.into_table()
    };
    let table = run(&mut env, &tasks::searchtrack_task(), "SEARCHTRACK", 300);
    let searchtrack = cb_actors::memory::Schema {
        table,
        ..env.with_memory(&searchtrack)
    };
    let reachgrab = tasks::reachgrab_schema(2).expect("dexter builds");
    let mut env = SchemaEnv::new(
        RobotKind::Dexter,
        &reachgrab,
        &|_| Ok(searchtrack.clone()),
        Placement::DEXTER_REACH,
    )
    .expect("dexter builds");
    run(&mut env, &tasks::reachgrab_task(), "REACHGRAB", 60);
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--serve") {
        serve(&args[i + 1]);
        return;
    }
    println!("control cycle, Dexter reach law (2 controllers, 7 DOF), {CYCLES} cycles each");
    let d = direct();
    d.print(None);
    in_process().print(Some(&d));
    across_processes().print(Some(&d));
    learning();
}
