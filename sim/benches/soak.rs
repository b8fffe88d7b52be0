//! A live law soaked for minutes while a client churns beside it (issue 17, item 4): resident
//! memory must stay flat and the law must step on (almost) every frame.
//!
//! Dexter is served at real time in a child process (`remote`, a frame every 5 ms); a law in
//! this process (`bench`) drives its head toward a reference that the churning client moves
//! every two seconds. The client, another child process, loops over: subscribing to the law's
//! status and to the robot's frames and dropping the subscription after a notification; a valid
//! `get` of a sensor; malformed requests (random bytes, an unknown operation, an unsupported
//! version, JSON that is not a request) to the sensor and to the law; a refused law text and a
//! refused reference value; a directory lookup; a liveliness query. Every minute the program
//! prints the three processes' resident memory and the frames the law missed (the robot's
//! clock over its step, against the law's cycles). It fails if any answer is not the one
//! documented, a request goes unanswered, the law misses more than one frame in a thousand
//! (the bound `docs/PROTOCOL.md` states), or a process's memory grows by more than 8 MiB
//! between the first sample and the last.
//!
//! `cargo bench --workspace --bench soak [-- --minutes N]` (default 10 minutes).

mod support;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use cb_actors::contract::{LawStatus, ServiceKind};
use cb_actors::{Law, LawConfig, ReferenceService, syntax};
use cb_runtime::node::{Filter, Node, NodeConfig, NodeError};
use cb_runtime::wire::{self, Operation, Outcome, Uri};
use cb_services::{Signal, SignalType};
use cb_sim::SimConfig;
use cb_testkit::{ChildGuard, rss_kib, socket};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

const LIMIT: Duration = Duration::from_secs(30);
/// The most frames a law may miss, per frame (`docs/PROTOCOL.md`).
const MISSED_BOUND: f64 = 1e-3;
/// The most a process's resident memory may grow from the first sample to the last.
const GROWTH_BOUND_KIB: i64 = 8 * 1024;
const LAW: &str = "hooke(remote/head.joints, bench/look, remote/head)";

/// The code of a raw reply (`ok` for a served request).
fn code_of(reply: Result<Vec<u8>, NodeError>) -> String {
    match reply {
        Ok(bytes) => match wire::decode_reply(&bytes) {
            Ok(reply) => match reply.outcome {
                Outcome::Ok(_) => "ok".into(),
                Outcome::Error(e) => serde_json::to_string(&e.code)
                    .expect("codes serialize")
                    .trim_matches('"')
                    .to_string(),
            },
            Err(e) => format!("undecodable reply: {e}"),
        },
        Err(NodeError::Timeout(_)) => "unanswered".into(),
        Err(e) => format!("no reply: {e}"),
    }
}

/// A request's envelope around `body`.
fn request(body: serde_json::Value) -> Vec<u8> {
    let mut envelope = json!({"v": 1});
    for (k, v) in body.as_object().expect("an object") {
        envelope[k] = v.clone();
    }
    serde_json::to_vec(&envelope).expect("serializes")
}

/// What the churning client did: answers by (operation, code), and the ones not as documented.
#[derive(Default)]
struct Churn {
    answers: BTreeMap<(String, String), u64>,
    /// The first 20 answers not as documented, and how many more there were.
    wrong: Vec<String>,
    more: u64,
}

impl Churn {
    fn note(&mut self, op: &str, expected: &str, got: String) {
        if got != expected {
            if self.wrong.len() < 20 {
                self.wrong
                    .push(format!("{op}: expected {expected}, got {got}"));
            } else {
                self.more += 1;
            }
        }
        *self.answers.entry((op.into(), got)).or_default() += 1;
    }
}

/// The churning client: loops for `seconds`, then prints what it did, one line per (operation,
/// code), `wrong: ...` for each answer not as documented, and `done`.
fn churn(links: &[&str], seconds: u64) {
    let node = Node::start(&NodeConfig::new("churn", &[], links)).expect("the client's node");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a runtime");
    let churn = rt.block_on(async {
        let uri = |s: &str| Uri::parse(s).expect("a uri");
        let (law, sensor, look) = (
            uri("cb/bench/law/soak"),
            uri("cb/remote/sensor/head.joints"),
            uri("cb/bench/reference/look"),
        );
        let robots = Filter {
            kind: Some(ServiceKind::Robot.to_string()),
            ..Filter::default()
        };
        let frames = loop {
            match node.lookup(&robots).await {
                Ok(found) if !found.is_empty() => break found[0].uri.frame_key(),
                _ => tokio::time::sleep(Duration::from_millis(50)).await,
            }
        };
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let mut c = Churn::default();
        let (start, mut moved) = (Instant::now(), Instant::now());
        let mut toward = 0usize;
        while start.elapsed() < Duration::from_secs(seconds) {
            if moved.elapsed() >= Duration::from_secs(2) {
                moved = Instant::now();
                toward += 1;
                let value = if toward.is_multiple_of(2) {
                    [0.6, 0.3]
                } else {
                    [-0.6, -0.2]
                };
                let got = node
                    .call(
                        &look,
                        Operation::Replace {
                            state: json!({"value": value}),
                        },
                    )
                    .await;
                c.note(
                    "move the reference",
                    "ok",
                    got.map_or_else(|e| e.to_string(), |_| "ok".into()),
                );
            }
            match rng.gen_range(0..9) {
                0 => {
                    let got = match node.subscribe(&law).await {
                        Ok(sub) => match tokio::time::timeout(LIMIT, sub.next()).await {
                            Ok(Some(_)) => "ok".to_string(),
                            Ok(None) => "subscription ended".into(),
                            Err(_) => "unanswered".into(),
                        },
                        Err(e) => e.to_string(),
                    };
                    c.note("subscribe to the law's status", "ok", got);
                }
                1 => {
                    let session = node.session().clone();
                    let key = frames.clone();
                    let got = async move {
                        let sub = session
                            .declare_subscriber(key)
                            .await
                            .map_err(|e| e.to_string())?;
                        let got = tokio::time::timeout(LIMIT, sub.recv_async()).await;
                        sub.undeclare().await.map_err(|e| e.to_string())?;
                        match got {
                            Ok(Ok(_)) => Ok("ok".to_string()),
                            Ok(Err(e)) => Err(e.to_string()),
                            Err(_) => Ok("unanswered".into()),
                        }
                    }
                    .await
                    .unwrap_or_else(|e| e);
                    c.note("subscribe to the robot's frames", "ok", got);
                }
                2 => {
                    let got = node.call_raw(&sensor, request(json!({"op": "get"}))).await;
                    c.note("get a sensor", "ok", code_of(got));
                }
                3 => {
                    let n = rng.gen_range(1..300);
                    let mut bytes: Vec<u8> = (0..n).map(|_| rng.r#gen()).collect();
                    bytes[0] = b'#';
                    let to = if rng.r#gen() { &sensor } else { &law };
                    c.note(
                        "random bytes",
                        "bad_json",
                        code_of(node.call_raw(to, bytes).await),
                    );
                }
                4 => {
                    let to = if rng.r#gen() { &sensor } else { &law };
                    let got = node.call_raw(to, request(json!({"op": "explode"}))).await;
                    c.note("an unknown operation", "unknown_op", code_of(got));
                    let got = node.call_raw(to, br#"{"v":2,"op":"get"}"#.to_vec()).await;
                    c.note("version 2", "unsupported_version", code_of(got));
                    let got = node.call_raw(to, br#"[1,2,3]"#.to_vec()).await;
                    c.note("JSON that is not a request", "bad_request", code_of(got));
                }
                5 => {
                    let body =
                        json!({"op": "replace", "state": {"law": "hooke(remote/head.joints"}});
                    let got = node.call_raw(&law, request(body)).await;
                    c.note(
                        "a law text that does not parse",
                        "invalid_state",
                        code_of(got),
                    );
                    let body = json!({"op": "replace", "state": {"value": [1.0, 2.0, 3.0]}});
                    let got = node.call_raw(&look, request(body)).await;
                    c.note(
                        "a reference of the wrong size",
                        "invalid_state",
                        code_of(got),
                    );
                }
                6 => {
                    let got = node.lookup(&Filter::default()).await;
                    let got = match got {
                        Ok(found) if found.len() > 10 => "ok".to_string(),
                        Ok(found) => format!("{} services", found.len()),
                        Err(e) => e.to_string(),
                    };
                    c.note("look up the directory", "ok", got);
                }
                7 => {
                    let session = node.session().clone();
                    let got = async move {
                        let replies = session
                            .liveliness()
                            .get("cb/@live/**")
                            .await
                            .map_err(|e| e.to_string())?;
                        let mut tokens = 0;
                        while let Ok(Ok(_)) =
                            tokio::time::timeout(Duration::from_secs(1), replies.recv_async()).await
                        {
                            tokens += 1;
                        }
                        Ok::<_, String>(if tokens > 0 {
                            "ok".into()
                        } else {
                            "no tokens".into()
                        })
                    }
                    .await
                    .unwrap_or_else(|e| e);
                    c.note("query the liveliness tokens", "ok", got);
                }
                _ => {
                    let got = node.call(&law, Operation::Get).await;
                    let got = got.map_or_else(|e| e.to_string(), |_| "ok".into());
                    c.note("get the law's status", "ok", got);
                }
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        c
    });
    for ((op, code), n) in &churn.answers {
        println!("{op}\t{code}\t{n}");
    }
    for wrong in &churn.wrong {
        println!("wrong: {wrong}");
    }
    if churn.more > 0 {
        println!("wrong: {} more", churn.more);
    }
    println!("done");
}

/// One sample: when, the law's cycle and the robot's clock at it, and each process's memory.
struct Sample {
    at: Duration,
    cycle: u64,
    time: f64,
    rss: [i64; 3],
}

fn sample(started: Instant, status: &LawStatus, pids: [u32; 3]) -> Sample {
    Sample {
        at: started.elapsed(),
        cycle: status.cycle,
        time: status.time,
        rss: pids.map(|pid| rss_kib(pid) as i64),
    }
}

fn mib(kib: i64) -> String {
    format!("{:.1}", kib as f64 / 1024.0)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let after = |flag: &str| args.iter().position(|a| a == flag).map(|i| &args[i + 1..]);
    if let Some(rest) = after("--robot") {
        return support::serve_dexter(&rest[0]);
    }
    if let Some(rest) = after("--churn") {
        return churn(&[&rest[0], &rest[1]], rest[2].parse().expect("seconds"));
    }
    let minutes: f64 = after("--minutes").map_or(10.0, |r| r[0].parse().expect("minutes"));
    let seconds = (minutes * 60.0).round() as u64;
    let me = std::env::current_exe().expect("this program");
    let (robot_link, bench_link) = (socket("soak-robot"), socket("soak-bench"));
    let mut robot = ChildGuard::spawn(
        Command::new(&me)
            .args(["--robot", &robot_link])
            .stdout(Stdio::piped()),
    )
    .expect("the robot starts");
    assert_eq!(robot.first_line(LIMIT).trim(), "ready");
    let node = Arc::new(
        Node::start(&NodeConfig::new("bench", &[&bench_link], &[&robot_link])).expect("a node"),
    );
    let dt = SimConfig::default().dt;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a runtime");
    let begun = rt.block_on(async {
        tokio::time::timeout(LIMIT, async {
            support::robot_found(&node).await;
            let start = Signal::new(SignalType::configuration("pan_tilt", 2), [0.6, 0.3]).unwrap();
            let look = node
                .serve_async("reference", "look", ReferenceService::holding(start))
                .await
                .unwrap();
            let law = syntax::parse(LAW).unwrap();
            let law = Law::start(Arc::clone(&node), "soak", law, LawConfig::default())
                .await
                .expect("the law binds");
            (law, look)
        })
        .await
    });
    let (law, _look) = begun.expect("the law starts in time");
    let mut churner = ChildGuard::spawn(
        Command::new(&me)
            .args(["--churn", &bench_link, &robot_link, &seconds.to_string()])
            .stdout(Stdio::piped()),
    )
    .expect("the client starts");
    let pids = [robot.0.id(), std::process::id(), churner.0.id()];
    println!(
        "soak: {LAW} on Dexter at real time (a frame every {:.0} ms), a client churning beside \
         it, {minutes} minutes",
        dt * 1e3
    );
    println!(
        "| minute | law cycles | frames (robot clock / step) | missed | robot MiB | law MiB | client MiB |"
    );
    println!("|---|---|---|---|---|---|---|");
    // Warm up before the first sample: the processes' memory settles in the first seconds.
    let warm = Duration::from_secs(10.min(seconds / 4));
    std::thread::sleep(warm);
    let started = Instant::now();
    let first = sample(started, &law.status(), pids);
    let mut samples = vec![first];
    let every = Duration::from_secs(60.min(seconds.max(4) / 4));
    let end = Duration::from_secs(seconds) - warm;
    while started.elapsed() < end {
        std::thread::sleep(every.min(end.saturating_sub(started.elapsed())));
        let s = sample(started, &law.status(), pids);
        let p = samples.last().expect("a first sample");
        let frames = ((s.time - p.time) / dt).round() as i64;
        let cycles = (s.cycle - p.cycle) as i64;
        println!(
            "| {:.1} | {cycles} | {frames} | {} | {} | {} | {} |",
            s.at.as_secs_f64() / 60.0,
            (frames - cycles).max(0),
            mib(s.rss[0]),
            mib(s.rss[1]),
            mib(s.rss[2])
        );
        samples.push(s);
    }
    let (first, last) = (&samples[0], samples.last().expect("samples"));
    let frames = ((last.time - first.time) / dt).round() as i64;
    let cycles = (last.cycle - first.cycle) as i64;
    let missed = (frames - cycles).max(0);
    // The client's report.
    let stdout = churner.0.stdout.take().expect("piped");
    let mut report = Vec::new();
    for line in BufReader::new(stdout).lines() {
        let line = line.expect("the client's report");
        if line == "done" {
            break;
        }
        report.push(line);
    }
    let wrong: Vec<&String> = report.iter().filter(|l| l.starts_with("wrong: ")).collect();
    let mut requests = 0u64;
    println!("\nthe client's requests, by answer:");
    for line in report.iter().filter(|l| !l.starts_with("wrong: ")) {
        let n: u64 = line
            .rsplit('\t')
            .next()
            .and_then(|n| n.parse().ok())
            .unwrap_or(0);
        requests += n;
        println!("  {}", line.replace('\t', "  "));
    }
    for w in &wrong {
        println!("  {w}");
    }
    let status = law.status();
    let growth = [0, 1, 2].map(|i| last.rss[i] - first.rss[i]);
    println!(
        "\n{requests} requests in {:.0} s ({:.0}/s); law cycles {cycles} over {frames} frames, \
         missed {missed} ({:.2e} per frame, bound {MISSED_BOUND:.0e}); the law's phase at the end \
         {:?}, its error {:?}; memory growth from the first sample to the last: robot {} MiB, \
         law {} MiB, client {} MiB (bound {} MiB)",
        seconds,
        requests as f64 / seconds as f64,
        missed as f64 / frames.max(1) as f64,
        status.phase,
        status.error,
        mib(growth[0]),
        mib(growth[1]),
        mib(growth[2]),
        mib(GROWTH_BOUND_KIB),
    );
    rt.block_on(async { tokio::time::timeout(LIMIT, law.stop()).await })
        .expect("the law stops in time");
    churner.kill();
    robot.kill();
    let mut failed = Vec::new();
    if !wrong.is_empty() {
        failed.push(format!("{} answers not as documented", wrong.len()));
    }
    if missed as f64 > MISSED_BOUND * frames as f64 {
        failed.push(format!("{missed} frames missed"));
    }
    if growth.iter().any(|g| *g > GROWTH_BOUND_KIB) {
        failed.push("memory grew".into());
    }
    if frames <= 0 {
        failed.push("the robot's clock did not advance".into());
    }
    if !failed.is_empty() {
        eprintln!("soak failed: {}", failed.join("; "));
        std::process::exit(1);
    }
}
