//! One million requests, malformed and valid interleaved, sent to a live node from several
//! clients at once (issue 17, item 3): every bad one must be answered with its documented error
//! code, every valid one served, none left unanswered, the node alive at the end, and its
//! resident memory flat (printed at the start and the end).
//!
//! `cargo bench --workspace --bench hostile [-- --messages N]`. The node is `cb-runtime-serve`
//! in a child process (the `posture` service: three numbers), over TCP loopback; the clients are
//! plain Zenoh sessions in this process, as a client in any language would be. Each sends its
//! share with up to 32 requests in flight. The mix, by message index: a valid get and a valid
//! replace; not JSON (random bytes of a seeded stream, text with NaN); JSON that is not a request;
//! an unsupported version; an unknown operation; a state the service refuses; and, one in ten
//! thousand, a payload over the 1 MiB limit. Exits non-zero if any answer is not the one
//! documented, or any request went unanswered.

use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use cb_runtime::wire::{self, MAX_PAYLOAD, Outcome};
use cb_testkit::{ChildGuard, rss_kib};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::task::JoinSet;

const CLIENTS: usize = 4;
const IN_FLIGHT: usize = 32;
const KEY: &str = "cb/hostile/reference/posture";

/// Message `i` of a client's stream, and the answer the protocol documents for it (`ok`, or an
/// error code).
fn message(i: u64, rng: &mut ChaCha8Rng) -> (Vec<u8>, &'static str) {
    if i % 10_000 == 9_999 {
        return (vec![b' '; MAX_PAYLOAD + 1], "too_large");
    }
    match i % 10 {
        0 | 5 => (br#"{"v":1,"op":"get"}"#.to_vec(), "ok"),
        1 => {
            let q: [f64; 3] = [rng.r#gen(), rng.r#gen(), rng.r#gen()];
            let text = format!(r#"{{"v":1,"op":"replace","state":{}}}"#, json(&q));
            (text.into_bytes(), "ok")
        }
        2 => {
            // Random bytes that do not open a JSON value.
            let n = rng.gen_range(1..200);
            let mut bytes: Vec<u8> = (0..n).map(|_| rng.r#gen()).collect();
            bytes[0] = b'#';
            (bytes, "bad_json")
        }
        3 => (
            br#"{"v":1,"op":"replace","state":[NaN,1,2]}"#.to_vec(),
            "bad_json",
        ),
        4 => (br#"[1,2,3]"#.to_vec(), "bad_request"),
        6 => (br#"{"v":2,"op":"get"}"#.to_vec(), "unsupported_version"),
        7 => (br#"{"v":1,"op":"explode"}"#.to_vec(), "unknown_op"),
        8 => (
            br#"{"v":1,"op":"replace","state":[1,2]}"#.to_vec(),
            "invalid_state",
        ),
        _ => (br#"{"v":1}"#.to_vec(), "bad_request"),
    }
}

fn json(v: &impl serde::Serialize) -> String {
    serde_json::to_string(v).expect("serializes")
}

#[derive(Default)]
struct Tally {
    /// Answers by code (`ok` for a served request).
    answers: BTreeMap<String, u64>,
    /// Answers other than the documented one: (expected, got).
    wrong: BTreeMap<(String, String), u64>,
    unanswered: u64,
}

async fn client(session: zenoh::Session, share: u64, seed: u64, tally: Arc<Mutex<Tally>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut flying = JoinSet::new();
    for i in 0..share {
        if flying.len() >= IN_FLIGHT {
            flying.join_next().await;
        }
        let (payload, expected) = message(i, &mut rng);
        let (session, tally) = (session.clone(), Arc::clone(&tally));
        flying.spawn(async move {
            let got = ask(&session, payload).await;
            let mut t = tally.lock().unwrap();
            match got {
                Some(code) => {
                    if code != expected {
                        *t.wrong.entry((expected.into(), code.clone())).or_default() += 1;
                    }
                    *t.answers.entry(code).or_default() += 1;
                }
                None => t.unanswered += 1,
            }
        });
    }
    while flying.join_next().await.is_some() {}
}

/// The code of the node's answer (`ok` for a served request), or `None` if none came.
async fn ask(session: &zenoh::Session, payload: Vec<u8>) -> Option<String> {
    let replies = session
        .get(KEY)
        .payload(payload)
        .timeout(Duration::from_secs(10))
        .await
        .ok()?;
    let reply = replies.recv_async().await.ok()?;
    let sample = reply.result().ok()?;
    match wire::decode_reply(&sample.payload().to_bytes()) {
        Ok(reply) => match reply.outcome {
            Outcome::Ok(_) => Some("ok".into()),
            Outcome::Error(error) => Some(json(&error.code).trim_matches('"').to_string()),
        },
        Err(e) => Some(format!("undecodable reply: {e}")),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let messages: u64 = args
        .iter()
        .position(|a| a == "--messages")
        .and_then(|i| args.get(i + 1)?.parse().ok())
        .unwrap_or(1_000_000);
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .expect("a free port")
        .local_addr()
        .expect("its address")
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut node = ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_cb-runtime-serve"))
            .args(["hostile", &endpoint])
            .stdout(Stdio::piped()),
    )
    .expect("the node starts");
    let line = node.first_line(Duration::from_secs(30));
    assert!(line.starts_with("ready"), "{line}");
    let pid = node.0.id();

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a runtime");
    let sessions: Vec<zenoh::Session> = rt.block_on(async {
        let mut out = Vec::new();
        for _ in 0..CLIENTS {
            let mut config = zenoh::Config::default();
            config.insert_json5("mode", r#""peer""#).unwrap();
            config
                .insert_json5("connect/endpoints", &json(&[&endpoint]))
                .unwrap();
            config.insert_json5("listen/endpoints", "[]").unwrap();
            config
                .insert_json5("scouting/multicast/enabled", "false")
                .unwrap();
            out.push(zenoh::open(config).await.expect("a client session"));
        }
        // Every client answered once before the count starts.
        for s in &out {
            let deadline = Instant::now() + Duration::from_secs(10);
            while ask(s, br#"{"v":1,"op":"get"}"#.to_vec()).await.as_deref() != Some("ok") {
                assert!(Instant::now() < deadline, "the node never answered");
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
        out
    });
    let rss_start = rss_kib(pid);
    println!(
        "{messages} requests to a live node from {CLIENTS} clients, {IN_FLIGHT} in flight each; \
         node resident memory at the start {:.1} MiB",
        rss_start as f64 / 1024.0
    );
    let tally = Arc::new(Mutex::new(Tally::default()));
    let started = Instant::now();
    // The node's resident memory every two seconds while the requests go: flat is a plateau,
    // not a climb.
    let samples = Arc::new(Mutex::new(Vec::new()));
    let sampling = {
        let samples = Arc::clone(&samples);
        rt.spawn(async move {
            loop {
                tokio::time::sleep(Duration::from_secs(2)).await;
                samples.lock().unwrap().push(rss_kib(pid));
            }
        })
    };
    rt.block_on(async {
        let mut clients = JoinSet::new();
        for (c, session) in sessions.iter().enumerate() {
            let share =
                messages / CLIENTS as u64 + u64::from((c as u64) < messages % CLIENTS as u64);
            clients.spawn(client(session.clone(), share, c as u64, Arc::clone(&tally)));
        }
        while clients.join_next().await.is_some() {}
    });
    let elapsed = started.elapsed().as_secs_f64();
    sampling.abort();
    let alive = node.0.try_wait().expect("the node's state").is_none();
    let still = rt.block_on(ask(&sessions[0], br#"{"v":1,"op":"get"}"#.to_vec()));
    let rss_end = rss_kib(pid);
    let t = tally.lock().unwrap();
    println!(
        "  {:.0} requests/s over {elapsed:.1} s; node alive at the end: {alive}, still serving: {}",
        messages as f64 / elapsed,
        still.as_deref() == Some("ok")
    );
    for (code, n) in &t.answers {
        println!("  {code:<20} {n}");
    }
    println!(
        "  unanswered {}; answers not as documented {}; node resident memory at the end {:.1} MiB \
         ({:+.1} MiB)",
        t.unanswered,
        t.wrong.values().sum::<u64>(),
        rss_end as f64 / 1024.0,
        (rss_end as f64 - rss_start as f64) / 1024.0
    );
    let series: Vec<String> = samples
        .lock()
        .unwrap()
        .iter()
        .map(|k| format!("{:.1}", *k as f64 / 1024.0))
        .collect();
    println!(
        "  node resident memory every 2 s (MiB): {}",
        series.join(" ")
    );
    for ((expected, got), n) in &t.wrong {
        println!("    expected {expected}, got {got}: {n}");
    }
    let failed =
        !t.wrong.is_empty() || t.unanswered > 0 || !alive || still.as_deref() != Some("ok");
    drop(t);
    rt.block_on(async {
        for s in sessions {
            let _ = s.close().await;
        }
    });
    if failed {
        std::process::exit(1);
    }
}
