//! What a request costs through our layers, against the baseline underneath it, in one run.
//!
//! - In process: a request/response to an actix actor hosting a service, against the same
//!   operation as a direct method call; and a call through the node's in-process fast path.
//! - Across processes over Zenoh on TCP loopback: our service's Get round trip against a raw
//!   Zenoh get/queryable round trip to the same peer process, and the raw put/subscribe
//!   ping-pong for reference.
//!
//! Prints p50 and p99 of each and the ratios. Run: `cargo bench -p cb-runtime --bench hops`.

use std::hint::black_box;
use std::process::{Command, Stdio};

use cb_testkit::ChildGuard;
use std::time::{Duration, Instant};

use actix::Actor;
use cb_runtime::node::{JsonService, Node, NodeConfig, Service, ServiceActor, ServiceRequest};
use cb_runtime::wire::{Contract, Operation, Uri};
use serde_json::json;

const SAMPLES: usize = 3000;
const WARMUP: usize = 300;

fn number() -> JsonService {
    JsonService::new(
        Contract {
            name: "number".into(),
            version: 1,
        },
        "number",
        json!(1.5),
        |_| Ok(()),
    )
}

/// p50 and p99 of `samples` durations, in microseconds.
fn percentiles(mut samples: Vec<Duration>) -> (f64, f64) {
    samples.sort();
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q) as usize].as_secs_f64() * 1e6;
    (at(0.5), at(0.99))
}

fn report(name: &str, (p50, p99): (f64, f64)) {
    println!("  {name:<44} p50 {p50:>9.3} us   p99 {p99:>9.3} us");
}

/// Times `n` runs of an async operation on a runtime, one sample each (after a warm-up).
fn time_async<F: Future>(rt: &tokio::runtime::Runtime, mut op: impl FnMut() -> F) -> Vec<Duration> {
    rt.block_on(async {
        for _ in 0..WARMUP {
            op().await;
        }
        let mut out = Vec::with_capacity(SAMPLES);
        for _ in 0..SAMPLES {
            let t = Instant::now();
            op().await;
            out.push(t.elapsed());
        }
        out
    })
}

/// Mean time of one operation over `n` back-to-back runs (for sub-microsecond operations).
fn mean_ns(n: u32, mut op: impl FnMut()) -> f64 {
    for _ in 0..n / 10 {
        op();
    }
    let t = Instant::now();
    for _ in 0..n {
        op();
    }
    t.elapsed().as_secs_f64() * 1e9 / f64::from(n)
}

fn in_process() {
    println!("in process:");
    let direct = number();
    let direct_ns = mean_ns(200_000, || {
        black_box(direct.get());
    });
    let system = actix::System::new();
    let actor_ns = system.block_on(async {
        let addr = ServiceActor(number()).start();
        for _ in 0..10_000 {
            let _ = addr.send(ServiceRequest(Operation::Get)).await;
        }
        let n = 100_000u32;
        let t = Instant::now();
        for _ in 0..n {
            black_box(addr.send(ServiceRequest(Operation::Get)).await.ok());
        }
        t.elapsed().as_secs_f64() * 1e9 / f64::from(n)
    });
    println!("  direct method call                            {direct_ns:>9.1} ns");
    println!("  actix actor request/response                  {actor_ns:>9.1} ns");
    println!(
        "  actor hop overhead                            {:>9.1} ns (target: under 1000 ns)",
        actor_ns - direct_ns
    );

    let node = Node::start(&NodeConfig::new("benchlocal", &[], &[])).expect("node");
    let handle = node.serve("sensor", "n", number()).expect("serve");
    let uri = handle.uri().clone();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let fast = percentiles(time_async(&rt, || async {
        node.call(&uri, Operation::Get).await.expect("call")
    }));
    report("node fast path call (same process)", fast);
}

fn across_processes() {
    println!("across processes, Zenoh over TCP loopback:");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .expect("port")
        .local_addr()
        .expect("addr")
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut child = ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_cb-runtime-serve"))
            .args(["benchpeer", &endpoint, "--raw"])
            .stdout(Stdio::piped()),
    )
    .expect("peer starts");
    let line = child.first_line(Duration::from_secs(30));
    assert!(line.starts_with("ready"), "{line}");

    let node = Node::start(&NodeConfig::new("benchclient", &[], &[&endpoint])).expect("node");
    let uri = Uri::new("benchpeer", "reference", "posture").expect("uri");
    let session = node.session().clone();
    // Raw Zenoh runs on a multi-thread runtime of its own, as a plain Zenoh user's would.
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(async {
        // Wait until the peer answers both ways.
        let deadline = Instant::now() + Duration::from_secs(10);
        while node.call(&uri, Operation::Get).await.is_err() {
            assert!(Instant::now() < deadline, "the peer never answered");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    let payload = vec![7u8; 64];
    let raw_get = percentiles(time_async(&rt, || {
        let (s, p) = (session.clone(), payload.clone());
        async move {
            let replies = s.get("bench/echo").payload(p).await.expect("get");
            replies.recv_async().await.expect("reply");
        }
    }));
    let ours = percentiles(time_async(&rt, || async {
        node.call(&uri, Operation::Get).await.expect("call")
    }));

    let (pong, ping) = rt.block_on(async {
        let pong = session.declare_subscriber("bench/pong").await.expect("sub");
        let ping = session.declare_publisher("bench/ping").await.expect("pub");
        (pong, ping)
    });
    // Let the subscription reach the peer before timing.
    rt.block_on(async {
        loop {
            ping.put(payload.clone()).await.expect("put");
            if tokio::time::timeout(Duration::from_millis(100), pong.recv_async())
                .await
                .is_ok()
            {
                break;
            }
        }
        while pong.try_recv().ok().flatten().is_some() {}
    });
    let pingpong = percentiles(time_async(&rt, || async {
        ping.put(payload.clone()).await.expect("put");
        pong.recv_async().await.expect("pong");
    }));
    report("raw zenoh get/queryable round trip", raw_get);
    report("our service Get round trip", ours);
    report("raw zenoh put/subscribe ping-pong", pingpong);
    println!(
        "  ours / raw get: p50 {:.2}x, p99 {:.2}x (target: at most 1.5x)",
        ours.0 / raw_get.0,
        ours.1 / raw_get.1
    );
    drop(child);
}

fn main() {
    // `cargo test --benches` runs bench targets with `--bench` absent: keep that quick.
    if std::env::args().any(|a| a == "--test" || a == "--list") {
        return;
    }
    in_process();
    across_processes();
}
