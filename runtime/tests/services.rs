//! Services over Zenoh between two nodes, and between two OS processes: discovery, Get, Update,
//! Subscribe, bad payloads, and a service vanishing with its process.
//!
//! Hermetic: unix-socket or loopback links only, multicast scouting off, explicit connect, every
//! await under a timeout. The client side runs on a current-thread runtime, as actix does.

use std::process::{Command, Stdio};
use std::time::Duration;

use cb_runtime::node::{Filter, JsonService, Node, NodeConfig, NodeError, Service, ServiceError};
use cb_runtime::wire::{Contract, ErrorCode, Operation, Uri};
use cb_testkit::{ChildGuard, block_on, socket};
use serde_json::{Value, json};
use tokio::time::timeout;

const LIMIT: Duration = Duration::from_secs(10);

/// A posture service: three finite numbers.
fn posture(initial: Value) -> JsonService {
    JsonService::new(
        Contract {
            name: "posture".into(),
            version: 1,
        },
        "configuration(arm, 3)",
        initial,
        |v| {
            let ok = v
                .as_array()
                .is_some_and(|a| a.len() == 3 && a.iter().all(Value::is_f64));
            if ok {
                Ok(())
            } else {
                Err(ServiceError::invalid_state(format!(
                    "a posture is 3 numbers, got {v}"
                )))
            }
        },
    )
}

/// Waits until `lookup` sees `n` services matching `filter` (discovery takes a moment).
async fn wait_for(node: &Node, filter: &Filter, n: usize) -> Vec<cb_runtime::wire::ServiceInfo> {
    timeout(LIMIT, async {
        loop {
            let found = node.lookup(filter).await.unwrap();
            if found.len() == n {
                return found;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await
    .unwrap_or_else(|_| panic!("the directory never showed {n} services for {filter:?}"))
}

#[test]
fn two_nodes_discover_get_update_subscribe_and_survive_bad_payloads() {
    let link = socket("pair");
    let server = Node::start(&NodeConfig::new("server", &[&link], &[])).unwrap();
    let client = Node::start(&NodeConfig::new("client", &[], &[&link])).unwrap();
    let service = server
        .serve("reference", "posture", posture(json!([0.0, 0.5, 1.0])))
        .unwrap();
    let uri = service.uri().clone();
    block_on(async {
        let found = wait_for(
            &client,
            &Filter {
                ty: Some("configuration(arm, 3)".into()),
                ..Filter::default()
            },
            1,
        )
        .await;
        assert_eq!(found[0].uri, uri);
        assert_eq!(found[0].contract.name, "posture");
        assert!(
            wait_for(
                &client,
                &Filter {
                    kind: Some("sensor".into()),
                    ..Filter::default()
                },
                0
            )
            .await
            .is_empty()
        );

        let call = |op| timeout(LIMIT, client.call(&uri, op));
        assert_eq!(
            call(Operation::Get).await.unwrap().unwrap(),
            json!([0.0, 0.5, 1.0])
        );

        let changes = timeout(LIMIT, client.subscribe(&uri))
            .await
            .unwrap()
            .unwrap();
        // Subscriptions take a moment to reach the publisher: update until a notification comes.
        let first = timeout(LIMIT, async {
            let mut x = 0.0;
            loop {
                x += 1.0;
                call(Operation::Replace {
                    state: json!([x, 0.5, 1.0]),
                })
                .await
                .unwrap()
                .unwrap();
                if let Ok(Some(n)) = timeout(Duration::from_millis(100), changes.next()).await {
                    return n;
                }
            }
        })
        .await
        .unwrap();
        assert_eq!(first.state[1], json!(0.5));

        // A refused state keeps the old one.
        let err = call(Operation::Replace {
            state: json!([1.0, "x", 2.0]),
        })
        .await
        .unwrap()
        .unwrap_err();
        assert!(
            matches!(err, NodeError::Remote { ref error, .. } if error.code == ErrorCode::InvalidState),
            "{err}"
        );
        let kept = call(Operation::Get).await.unwrap().unwrap();
        assert_eq!(kept[1], json!(0.5));

        // Bad payloads get structured errors, are counted, and the service keeps serving.
        for (bytes, code) in [
            (b"not json".to_vec(), "bad_json"),
            (br#"{"v":1,"op":"explode"}"#.to_vec(), "unknown_op"),
            (br#"{"v":7,"op":"get"}"#.to_vec(), "unsupported_version"),
            (vec![b' '; cb_runtime::wire::MAX_PAYLOAD + 1], "too_large"),
        ] {
            let reply = timeout(LIMIT, client.call_raw(&uri, bytes))
                .await
                .unwrap()
                .unwrap();
            let reply: Value = serde_json::from_slice(&reply).unwrap();
            assert_eq!(reply["error"]["code"], code, "{reply}");
        }
        assert_eq!(service.bad_requests(), 4);
        assert_eq!(call(Operation::Get).await.unwrap().unwrap(), kept);

        // Unknown URIs are a clear error.
        let ghost = Uri::new("server", "reference", "ghost").unwrap();
        let err = timeout(LIMIT, client.call(&ghost, Operation::Get))
            .await
            .unwrap()
            .unwrap_err();
        assert_eq!(err, NodeError::NotFound(ghost));
    });
    // The same node calls its own service on the fast path.
    let local = block_on(server.call(
        &uri,
        Operation::Update {
            patch: json!([9.0, 9.0, 9.0]),
        },
    ))
    .unwrap();
    assert_eq!(local, json!([9.0, 9.0, 9.0]));
    // A withdrawn service leaves the directory.
    drop(service);
    block_on(async { wait_for(&client, &Filter::default(), 0).await });
}

#[test]
fn a_service_of_another_process_is_found_used_and_gone_when_it_dies() {
    let link = socket("process");
    let mut child = ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_cb-runtime-serve"))
            .args(["child", &link])
            .stdout(Stdio::piped()),
    )
    .unwrap();
    // Wait for the child's `ready` line, so it listens before we connect.
    let line = child.first_line(LIMIT);
    assert!(
        line.starts_with("ready cb/child/reference/posture"),
        "{line}"
    );
    let client = Node::start(&NodeConfig::new("parent", &[], &[&link])).unwrap();
    block_on(async {
        let found = wait_for(
            &client,
            &Filter {
                name: Some("posture".into()),
                ..Filter::default()
            },
            1,
        )
        .await;
        let uri = found[0].uri.clone();
        assert_eq!(uri.node.as_str(), "child");
        let value = timeout(
            LIMIT,
            client.call(
                &uri,
                Operation::Update {
                    patch: json!([4.0, 5.0, 6.0]),
                },
            ),
        )
        .await
        .unwrap()
        .unwrap();
        assert_eq!(value, json!([4.0, 5.0, 6.0]));
        child.kill();
        wait_for(&client, &Filter::default(), 0).await;
    });
}

#[test]
fn an_actor_hosts_a_service_and_partners_are_found_or_created() {
    let link = socket("actor");
    let server = Node::start(&NodeConfig::new("actors", &[&link], &[])).unwrap();
    let client = Node::start(&NodeConfig::new("user", &[], &[&link])).unwrap();
    let system = actix::System::new();
    system.block_on(async {
        use actix::Actor;
        let addr = cb_runtime::node::ServiceActor(posture(json!([0.0, 0.0, 0.0]))).start();
        let contract = Contract { name: "posture".into(), version: 1 };
        let handle = server
            .serve_actor("effector", "arm", addr.recipient(), contract, "configuration(arm, 3)")
            .await
            .unwrap();
        let uri = handle.uri().clone();
        // Remote calls reach the actor through its mailbox; its state lives there.
        let found = wait_for(&client, &Filter { kind: Some("effector".into()), ..Filter::default() }, 1).await;
        assert_eq!(found[0].ty, "configuration(arm, 3)");
        let v = timeout(LIMIT, client.call(&uri, Operation::Replace { state: json!([1.0, 2.0, 3.0]) })).await.unwrap().unwrap();
        assert_eq!(v, json!([1.0, 2.0, 3.0]));
        let err = timeout(LIMIT, client.call(&uri, Operation::Update { patch: json!("no") })).await.unwrap().unwrap_err();
        assert!(matches!(err, NodeError::Remote { ref error, .. } if error.code == ErrorCode::InvalidState));
        // The same node calls its actor on the fast path.
        assert_eq!(timeout(LIMIT, server.call(&uri, Operation::Get)).await.unwrap().unwrap(), json!([1.0, 2.0, 3.0]));
        let info = timeout(LIMIT, client.call(&uri, Operation::Lookup)).await.unwrap().unwrap();
        assert_eq!(info["status"], "running");

        // Partner policies.
        use cb_runtime::node::PartnerPolicy::*;
        let make = || posture(json!([0.0, 0.0, 0.0]));
        let existing = timeout(LIMIT, client.partner("effector", "arm", UseExisting, make)).await.unwrap().unwrap();
        assert_eq!(existing.uri, uri);
        assert!(existing.created.is_none());
        let missing = timeout(LIMIT, client.partner("effector", "leg", UseExisting, make)).await.unwrap();
        assert!(matches!(missing, Err(NodeError::NotFound(_))));
        let made = timeout(LIMIT, client.partner("effector", "leg", UseExistingOrCreate, make)).await.unwrap().unwrap();
        assert_eq!(made.uri.node.as_str(), "user");
        assert!(made.created.is_some());
        let again = timeout(LIMIT, client.partner("effector", "leg", CreateAlways, make)).await.unwrap();
        assert!(matches!(again, Err(NodeError::Taken(_))), "{again:?}");
        // Drop is the teardown: later requests are refused as dropped.
        timeout(LIMIT, client.call(&uri, Operation::Drop)).await.unwrap().unwrap();
        let err = timeout(LIMIT, client.call(&uri, Operation::Get)).await.unwrap().unwrap_err();
        assert!(matches!(err, NodeError::Remote { ref error, .. } if error.code == ErrorCode::Dropped), "{err}");
        // Issue 12: a dropped service's liveliness token goes at once, so a listing by
        // liveliness no longer shows it, though its host still answers `dropped`.
        let arm = Filter {
            name: Some("arm".into()),
            ..Filter::default()
        };
        wait_for(&client, &arm, 0).await;
    });
}

/// A service that, like a robot's own, refuses to be dropped by a client.
struct Kept;

impl Service for Kept {
    fn contract(&self) -> Contract {
        Contract {
            name: "kept".into(),
            version: 1,
        }
    }
    fn type_name(&self) -> String {
        "number".into()
    }
    fn get(&self) -> Value {
        json!(1)
    }
    fn replace(&mut self, _: Value) -> Result<(), ServiceError> {
        Err(ServiceError::invalid_state("read-only"))
    }
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        Err(ServiceError::forbidden("it belongs to its robot"))
    }
}

/// Issue 12: a service that refuses `drop` answers `forbidden` and goes on serving, still live.
#[test]
fn a_refused_drop_is_forbidden_and_the_service_keeps_serving() {
    let link = socket("kept");
    let server = Node::start(&NodeConfig::new("owner", &[&link], &[])).unwrap();
    let client = Node::start(&NodeConfig::new("visitor", &[], &[&link])).unwrap();
    let _kept = server.serve("sensor", "kept", Kept).unwrap();
    let uri = Uri::new("owner", "sensor", "kept").unwrap();
    let filter = Filter {
        name: Some("kept".into()),
        ..Filter::default()
    };
    block_on(async {
        wait_for(&client, &filter, 1).await;
        let err = timeout(LIMIT, client.call(&uri, Operation::Drop))
            .await
            .unwrap()
            .unwrap_err();
        assert!(
            matches!(err, NodeError::Remote { ref error, .. } if error.code == ErrorCode::Forbidden),
            "{err}"
        );
        let value = timeout(LIMIT, client.call(&uri, Operation::Get))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(value, json!(1));
        assert_eq!(
            wait_for(&client, &filter, 1).await[0].status,
            cb_runtime::wire::Status::Running
        );
    });
}

#[test]
fn zenoh_config_files_are_loaded_and_bad_ones_refused() {
    let dir = std::env::temp_dir().join(format!("cb-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("zenoh.json5");
    let link = format!("unixsock-stream/{}", dir.join("cfg.sock").display());
    std::fs::write(&good, format!("{{ mode: \"peer\", listen: {{ endpoints: [\"{link}\"] }}, scouting: {{ multicast: {{ enabled: false }} }} }}")).unwrap();
    let mut config = NodeConfig::new("configured", &[], &[]);
    config.zenoh_config = Some(good);
    let node = Node::start(&config).unwrap();
    let client = Node::start(&NodeConfig::new("probe", &[], &[&link])).unwrap();
    let _s = node
        .serve("sensor", "x", posture(json!([0.0, 0.0, 0.0])))
        .unwrap();
    block_on(async { wait_for(&client, &Filter::default(), 1).await });

    let bad = dir.join("bad.json5");
    std::fs::write(&bad, "{ mode: ").unwrap();
    config.zenoh_config = Some(bad);
    let err = Node::start(&config).unwrap_err();
    assert!(
        matches!(err, NodeError::Config(ref m) if m.contains("bad.json5")),
        "{err}"
    );
    config.zenoh_config = Some(dir.join("missing.json5"));
    assert!(matches!(Node::start(&config), Err(NodeError::Config(_))));
    assert!(matches!(
        Node::start(&NodeConfig::new("bad name!", &[], &[])),
        Err(NodeError::Wire(_))
    ));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A service whose drop always ends it (as a running law's stop), counting the drops it took.
struct Ends(std::sync::Arc<std::sync::atomic::AtomicUsize>);

impl Service for Ends {
    fn contract(&self) -> Contract {
        Contract {
            name: "ends".into(),
            version: 1,
        }
    }
    fn type_name(&self) -> String {
        "number".into()
    }
    fn get(&self) -> Value {
        json!(2)
    }
    fn replace(&mut self, _: Value) -> Result<(), ServiceError> {
        Err(ServiceError::invalid_state("read-only"))
    }
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        self.0.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        Ok(())
    }
    fn drop_ends(&self) -> bool {
        true
    }
}

/// Issue 13: requests from the service's own node go through its interleave as the network's do;
/// a drop that ends the service is its teardown: it runs once, reads racing it are answered
/// (served or `dropped`, none left waiting), and every later request, local or remote, is
/// `dropped`.
#[test]
fn a_drop_that_ends_a_service_is_its_teardown_for_local_and_remote_callers() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let link = socket("ends");
    let server = Arc::new(Node::start(&NodeConfig::new("host", &[&link], &[])).unwrap());
    let client = Arc::new(Node::start(&NodeConfig::new("caller", &[], &[&link])).unwrap());
    let drops = Arc::new(AtomicUsize::new(0));
    let _ends = server
        .serve_as_actor("law", "ends", Ends(Arc::clone(&drops)))
        .unwrap();
    let uri = Uri::new("host", "law", "ends").unwrap();
    let filter = Filter {
        name: Some("ends".into()),
        ..Filter::default()
    };
    block_on(async {
        wait_for(&client, &filter, 1).await;
        assert_eq!(server.call(&uri, Operation::Get).await.unwrap(), json!(2));
        let mut calls = tokio::task::JoinSet::new();
        for i in 0..20 {
            let (node, uri) = if i % 2 == 0 {
                (Arc::clone(&server), uri.clone())
            } else {
                (Arc::clone(&client), uri.clone())
            };
            let op = if i == 10 {
                Operation::Drop
            } else {
                Operation::Get
            };
            calls.spawn(async move { timeout(LIMIT, node.call(&uri, op)).await });
        }
        while let Some(done) = calls.join_next().await {
            match done.unwrap().expect("no request is left waiting") {
                Ok(_) => {}
                Err(NodeError::Remote { error, .. }) => {
                    assert_eq!(error.code, ErrorCode::Dropped, "{error:?}")
                }
                Err(e) => panic!("a request racing the teardown: {e}"),
            }
        }
        assert_eq!(drops.load(Ordering::SeqCst), 1);
        for node in [&server, &client] {
            let err = timeout(LIMIT, node.call(&uri, Operation::Get))
                .await
                .unwrap()
                .unwrap_err();
            assert!(
                matches!(err, NodeError::Remote { ref error, .. } if error.code == ErrorCode::Dropped),
                "{err}"
            );
        }
    });
}
