//! Processes killed with `kill -9` (SIGKILL: no chance to clean up), and what survives.
//!
//! - **A robot under a running law.** Dexter served in a child process at real time, a law in
//!   this process driving its head (default `LawConfig`); the child killed, and the wall time
//!   until the law's status reads its controller absent (`-`), five times.
//! - **A learner in a loop of saves.** A child saves schemas into a store in a loop (three names,
//!   a generation number that goes up with every round, each save reported on its stdout once
//!   `SchemaStore::save` returned) and is killed at a seeded random moment, 200 times over the
//!   same store. After each kill every schema file must read, and every save the child reported
//!   must be there, at its generation or a later one. The program fails otherwise.
//!
//! Run: `cargo bench --workspace --bench kills` (about half a minute).

mod support;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use std::sync::Arc;

use cb_actors::memory::SchemaStore;
use cb_actors::{Law, LawConfig, ReferenceService, syntax};
use cb_runtime::node::{Node, NodeConfig};
use cb_services::{Signal, SignalType};
use cb_testkit::{ChildGuard, bounded, socket};
use rand::{Rng, SeedableRng};

const LIMIT: Duration = Duration::from_secs(30);
const ROBOT_KILLS: usize = 5;

const KILLS: usize = 200;
const NAMES: [&str; 3] = ["alpha", "beta", "gamma"];

/// The child: saves the shipped SEARCHTRACK's schema under each name, generation after
/// generation from `from`, until it is killed.
fn saver(dir: &str, from: u64) {
    let store = SchemaStore::open(dir).expect("the store opens");
    let spec = cb_sim::specs::shipped("searchtrack").expect("a shipped spec");
    let mut schema = cb_sim::specs::bind(&spec, &[])
        .expect("it binds")
        .built
        .schema;
    let mut out = std::io::stdout().lock();
    for generation in from.. {
        for name in NAMES {
            schema.name = name.to_string();
            schema.provenance.episodes = generation;
            store.save(&schema).expect("the save");
            writeln!(out, "{name} {generation}").expect("stdout");
            out.flush().expect("stdout");
        }
    }
}

/// The wall time from the robot's kill to its law's controller reading `-`, each time.
fn robot_killed(me: &std::path::Path) -> Vec<Duration> {
    let mut times = Vec::new();
    for round in 0..ROBOT_KILLS {
        let link = socket(&format!("robot-{round}"));
        let mut child = ChildGuard::spawn(
            Command::new(me)
                .args(["--robot", &link])
                .stdout(Stdio::null()),
        )
        .expect("the robot starts");
        let node = Arc::new(Node::start(&NodeConfig::new("bench", &[], &[&link])).unwrap());
        let took = bounded(LIMIT, "the robot's kill", async {
            support::robot_found(&node).await;
            let far = Signal::new(SignalType::configuration("pan_tilt", 2), [2.4, 1.2]).unwrap();
            let _look = node
                .serve_async("reference", "look", ReferenceService::holding(far))
                .await
                .unwrap();
            let text = "hooke(remote/head.joints, bench/look, remote/head)";
            let law = syntax::parse(text).unwrap();
            let mut law = Law::start(Arc::clone(&node), "sweep", law, LawConfig::default())
                .await
                .expect("the law binds");
            while law.next_status().await.expect("a status").controllers[0]
                .phi
                .is_none()
            {}
            let killed = Instant::now();
            child.kill();
            while law.next_status().await.expect("a status").controllers[0]
                .phi
                .is_some()
            {}
            let took = killed.elapsed();
            law.stop().await;
            took
        });
        times.push(took);
    }
    times
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--saver") {
        saver(&args[i + 1], args[i + 2].parse().expect("a generation"));
        return;
    }
    if let Some(i) = args.iter().position(|a| a == "--robot") {
        support::serve_dexter(&args[i + 1]);
        return;
    }
    let me = std::env::current_exe().expect("this program");
    let mut times = robot_killed(&me);
    let ms: Vec<String> = times
        .iter()
        .map(|t| format!("{:.0}", t.as_secs_f64() * 1e3))
        .collect();
    times.sort();
    println!(
        "robot killed under a running law, {ROBOT_KILLS} times: its controller read `-` after {} ms \
         (median {:.0} ms; the law's default staleness limit is {:?}; target 100 ms)",
        ms.join(", "),
        times[times.len() / 2].as_secs_f64() * 1e3,
        LawConfig::default().stale_after.expect("a limit"),
    );
    let dir = std::env::temp_dir().join(format!("cb-kills-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let store = SchemaStore::open(&dir).expect("the store opens");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(200);
    let mut confirmed: BTreeMap<String, u64> = BTreeMap::new();
    let (mut next, mut saves, mut leftovers) = (0u64, 0usize, 0usize);
    let start = Instant::now();
    for kill in 0..KILLS {
        let mut child = ChildGuard::spawn(
            Command::new(&me)
                .args(["--saver", dir.to_str().unwrap(), &next.to_string()])
                .stdout(Stdio::piped()),
        )
        .expect("the saver starts");
        let stdout = child.0.stdout.take().expect("piped");
        let (tx, rx) = mpsc::channel();
        let lines = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                let _ = tx.send(line);
            }
        });
        // Into the loop of saves, then a random moment in it (0 to 20 ms: several saves).
        let first = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("the saver saves");
        std::thread::sleep(Duration::from_micros(rng.gen_range(0..20_000)));
        child.kill();
        lines.join().expect("the reader thread");
        for line in std::iter::once(first).chain(rx.try_iter()) {
            let (name, generation) = line.split_once(' ').expect("`name generation`");
            let generation: u64 = generation.parse().expect("a generation");
            let seen = confirmed.entry(name.to_string()).or_insert(0);
            *seen = (*seen).max(generation);
            next = next.max(generation + 1);
            saves += 1;
        }
        let listed = store.list().expect("the store lists");
        for entry in &listed {
            if let Err(e) = &entry.schema {
                panic!("after kill {kill}: `{}` is corrupt: {e}", entry.name);
            }
        }
        for (name, generation) in &confirmed {
            let schema = store
                .load(name)
                .unwrap_or_else(|e| panic!("after kill {kill}: `{name}` is lost: {e}"));
            assert!(
                schema.provenance.episodes >= *generation,
                "after kill {kill}: `{name}` went back from generation {generation} to {}",
                schema.provenance.episodes
            );
        }
        leftovers = std::fs::read_dir(&dir)
            .expect("the store's directory")
            .filter(|e| {
                e.as_ref()
                    .is_ok_and(|e| e.file_name().to_string_lossy().starts_with('.'))
            })
            .count();
    }
    println!(
        "{KILLS} kills (SIGKILL at a random moment of a loop of saves) in {:.1} s: {saves} saves \
         reported done, 0 schemas corrupt, 0 lost or gone back; {leftovers} temporary files \
         left by interrupted saves (ignored by the store, which removes them when it opens once an hour old)",
        start.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
