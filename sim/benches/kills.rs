//! A learner's saves survive `kill -9`: a child process saves schemas into a store in a loop
//! (three names, a generation number that goes up with every round, each save reported on its
//! stdout once `SchemaStore::save` returned), and is killed with SIGKILL — no chance to clean up —
//! at a seeded random moment, 200 times over the same store. After each kill every schema file
//! must read, and every save the child reported must be there, at its generation or a later
//! one. The program fails otherwise, and prints the counts.
//!
//! Run: `cargo bench --workspace --bench kills` (about half a minute).

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use cb_actors::memory::SchemaStore;
use cb_testkit::ChildGuard;
use rand::{Rng, SeedableRng};

const KILLS: usize = 200;
const NAMES: [&str; 3] = ["alpha", "beta", "gamma"];

/// The child: saves the shipped SEARCHTRACK's schema under each name, generation after
/// generation from `from`, until it is killed.
fn saver(dir: &str, from: u64) {
    let store = SchemaStore::open(dir).expect("the store opens");
    let spec = cb_sim::specs::shipped("searchtrack").expect("a shipped spec");
    let mut schema = cb_sim::specs::bind(&spec).expect("it binds").built.schema;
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

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--saver") {
        saver(&args[i + 1], args[i + 2].parse().expect("a generation"));
        return;
    }
    let dir = std::env::temp_dir().join(format!("cb-kills-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let store = SchemaStore::open(&dir).expect("the store opens");
    let me = std::env::current_exe().expect("this program");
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
         left by interrupted saves (ignored by the store)",
        start.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
