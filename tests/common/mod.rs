//! What the live integration tests share.
// Each test binary uses a part of it.
#![allow(dead_code)]

use std::process::{Command, Output, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use cb_actors::contract::{LawStatus, ServiceKind};
use cb_actors::{Law, LawConfig, ReferenceService, syntax};
use cb_runtime::node::{Filter, NodeConfig};
use cb_runtime::node::{Node, ServiceHandle};
use cb_services::{Signal, SignalType};
use cb_testkit::{ChildGuard, bounded};

const LIMIT: Duration = Duration::from_secs(30);

/// `cb args` as a child under a guard, its stdout as given and its stderr the test's.
pub fn cb(args: &[&str], stdout: Stdio) -> ChildGuard {
    ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_cb"))
            .args(args)
            .stdout(stdout)
            .stderr(Stdio::inherit()),
    )
    .expect("cb starts")
}

/// `cb`, run from the project's root (so the paths the tests give are the repository's).
pub fn command() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cb"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// `cb sim <args> --listen <link>` with `env` set, once it serves an effector.
pub fn serve_sim(args: &[&str], link: &str, env: &[(&str, &std::path::Path)]) -> ChildGuard {
    let guard = ChildGuard::spawn(
        command()
            .arg("sim")
            .args(args)
            .args(["--listen", link])
            .envs(env.iter().copied())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit()),
    )
    .expect("cb sim starts");
    let node = Node::start(&NodeConfig::new("probe", &[], &[link])).unwrap();
    let filter = Filter {
        kind: Some(ServiceKind::Effector.to_string()),
        ..Filter::default()
    };
    bounded(LIMIT, "the simulator coming up", async {
        while node.lookup(&filter).await.unwrap().is_empty() {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
    guard
}

/// `cb args` with `env` set, to its end; killed (and the test failed) past `limit`.
pub fn run_cb(args: &[&str], env: &[(&str, &std::path::Path)], limit: Duration) -> Output {
    let mut child = command()
        .args(args)
        .envs(env.iter().copied())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cb runs");
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("cb {args:?} did not finish");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// Output as text.
pub fn text(out: &[u8]) -> String {
    String::from_utf8_lossy(out).into_owned()
}

/// A Zenoh router listening on `endpoint` (with the Zenoh configuration `config`, if any), once
/// it listens: `cb router`, or `zenohd` when the environment variable `CB_ZENOHD` names one
/// (`CB_ZENOHD=/path/to/zenohd cargo test --test routed --test secure` runs the router tests
/// against it).
pub fn router(endpoint: &str, config: Option<&std::path::Path>) -> ChildGuard {
    if let Some(socket) = endpoint.strip_prefix("unixsock-stream/") {
        let _ = std::fs::remove_file(socket);
    }
    let Some(zenohd) = std::env::var_os("CB_ZENOHD") else {
        let mut args = vec!["router", "--listen", endpoint];
        if let Some(c) = config {
            args.extend(["--zenoh-config", c.to_str().expect("a UTF-8 path")]);
        }
        let mut router = cb(&args, Stdio::piped());
        let line = router.first_line(LIMIT);
        assert!(line.contains("listening on"), "{line}");
        return router;
    };
    let mut command = Command::new(zenohd);
    command.args(["--listen", endpoint, "--no-multicast-scouting"]);
    if let Some(c) = config {
        command.arg("--config").arg(c);
    }
    let router = ChildGuard::spawn(command.stdout(Stdio::null()).stderr(Stdio::inherit()))
        .expect("zenohd starts");
    // zenohd says nothing when it listens: wait until its socket takes a connection.
    let deadline = std::time::Instant::now() + LIMIT;
    let listening = || match endpoint.split_once('/') {
        Some(("unixsock-stream", path)) => std::path::Path::new(path).exists(),
        Some((_, address)) => std::net::TcpStream::connect(address).is_ok(),
        None => panic!("an endpoint without a protocol: {endpoint}"),
    };
    while !listening() {
        assert!(
            std::time::Instant::now() < deadline,
            "zenohd never listened on {endpoint}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    router
}

/// The law's next status whose state is `state` (a predicate tuple such as `0` or `-`); panics
/// with the last status seen if none comes within 30 s.
pub async fn wait_for(law: &mut Law, state: &str) -> LawStatus {
    let state = state.parse().expect("a state");
    wait_until(law, &format!("{state}"), |s| s.state == state).await
}

/// The law's next status for which `ok` holds (`what` names it); panics with the last status
/// seen if none comes within 30 s.
pub async fn wait_until(law: &mut Law, what: &str, ok: impl Fn(&LawStatus) -> bool) -> LawStatus {
    let deadline = tokio::time::Instant::now() + LIMIT;
    let mut last = None;
    loop {
        let Ok(next) = tokio::time::timeout_at(deadline, law.next_status()).await else {
            panic!("the law never read {what}; its last status: {last:?}");
        };
        let s = next.expect("the law runs");
        if ok(&s) {
            return s;
        }
        last = Some(format!("{s}"));
    }
}

/// A slow sweep of Dexter's head far out, `hooke(dexter/head.joints, test/look, dexter/head)`,
/// started on `node` (named `test`) with the reference `look` it serves (held by the caller).
pub async fn start_sweep(node: &Arc<Node>) -> (Law, ServiceHandle) {
    let far = Signal::new(SignalType::configuration("pan_tilt", 2), [2.4, 1.2]).unwrap();
    let look = node
        .serve_async(
            ServiceKind::Reference.as_str(),
            "look",
            ReferenceService::holding(far),
        )
        .await
        .unwrap();
    let law = syntax::parse("hooke(dexter/head.joints, test/look, dexter/head)").unwrap();
    let config = LawConfig {
        call_timeout: Duration::from_millis(300),
        ..LawConfig::default()
    };
    let start = Law::start(Arc::clone(node), "sweep", law, config);
    let law = tokio::time::timeout(LIMIT, start).await.unwrap().unwrap();
    (law, look)
}
