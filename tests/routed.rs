//! A routed deployment, every part a process of its own: `cb router`, `cb sim` as its client,
//! and a law in this process, a client too. The router killed under the running law makes its
//! controllers read `-` while the law keeps running; a router started again on the same endpoint
//! is found by both clients, and the law drives the robot again, with nothing else restarted.
//!
//! Hermetic: a unix socket of the test's own, multicast scouting off, every wait bounded, every
//! child killed by a guard when the test ends.

use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::Duration;

use cb_actors::contract::{LawPhase, ServiceKind};
use cb_runtime::node::{Filter, Mode, Node, NodeConfig};
use cb_testkit::{ChildGuard, block_on, bounded, socket};

mod common;
use common::{cb, start_sweep, wait_for, wait_until};

const LIMIT: Duration = Duration::from_secs(30);

/// The router on `link` (`cb router`, or `zenohd` under `CB_ZENOHD`: `common::router`).
fn router(link: &str) -> ChildGuard {
    common::router(link, None)
}

#[test]
fn through_a_router_that_is_killed_and_started_again_the_law_holds_then_resumes() {
    let link = socket("routed");
    let mut first = router(&link);
    let sim = ["sim", "dexter", "--mode", "client", "--connect", &link];
    let _sim = cb(&sim, Stdio::null());
    let mut config = NodeConfig::new("test", &[], &[&link]);
    config.mode = Mode::Client;
    let node = Arc::new(Node::start(&config).expect("a client of the router"));
    let effectors = Filter {
        kind: Some(ServiceKind::Effector.to_string()),
        ..Filter::default()
    };
    bounded(LIMIT, "the simulator through the router", async {
        while node.lookup(&effectors).await.unwrap().is_empty() {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
    block_on(async {
        // Still active when the router goes.
        let (mut law, _look) = start_sweep(&node).await;
        wait_for(&mut law, "0").await;

        first.0.kill().expect("the router is killed");
        let _ = first.0.wait();
        let lost = wait_for(&mut law, "-").await;
        assert_eq!(lost.phase, LawPhase::Lost);
        assert!(lost.controllers[0].phi.is_none());
        assert!(
            !law.is_finished(),
            "the law keeps running, commanding nothing"
        );

        // (`router` blocks on its child's first line: from a thread of its own.)
        let _again = std::thread::scope(|s| s.spawn(|| router(&link)).join())
            .expect("the router starts again");
        let back = wait_until(&mut law, "a value again", |s| {
            s.controllers[0].phi.is_some()
        })
        .await;
        assert_eq!(back.phase, LawPhase::Running);
        law.stop().await;
    });
}

#[test]
fn a_client_without_a_router_or_that_listens_is_refused_clearly() {
    let refused = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_cb"))
            .args(args)
            .output()
            .expect("cb runs");
        assert!(!out.status.success(), "{args:?}");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let listens = refused(&["ls", "--mode", "client", "--listen", "tcp/127.0.0.1:0"]);
    assert!(listens.contains("a client does not listen"), "{listens}");
    let link = socket("nowhere");
    let nobody = refused(&["ls", "--mode", "client", "--connect", &link]);
    assert!(nobody.contains("cannot start node"), "{nobody}");
}
