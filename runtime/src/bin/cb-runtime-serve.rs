//! `cb-runtime-serve <node> <listen-endpoint> [--raw]`: serves one JSON state service, `posture`
//! (three finite numbers, contract `posture` v1), at `cb/<node>/reference/posture` until killed.
//!
//! A minimal peer for clients in other languages and for tests across processes. It prints
//! `ready <uri>` on standard output once the service is declared. With `--raw` it also answers
//! plain Zenoh on the same session, as the benchmark's baseline: a queryable at `bench/echo` that
//! replies with the query's payload, and a subscriber on `bench/ping` that puts each sample back
//! on `bench/pong`.

use std::io::Write;

use cb_runtime::node::{JsonService, Node, NodeConfig, ServiceError};
use cb_runtime::wire::Contract;
use serde_json::{Value, json};

fn main() -> std::process::ExitCode {
    // RUST_LOG, CB_LOG_FORMAT=json and CB_TRACE_CHROME=<file> apply (see cb_runtime::telemetry).
    let _telemetry =
        match cb_runtime::telemetry::init(&cb_runtime::telemetry::TelemetryConfig::from_env()) {
            Ok(guard) => guard,
            Err(e) => {
                eprintln!("error: {e}");
                return std::process::ExitCode::FAILURE;
            }
        };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (node, listen, raw) = match args.as_slice() {
        [node, listen] => (node, listen, false),
        [node, listen, flag] if flag == "--raw" => (node, listen, true),
        _ => {
            eprintln!("usage: cb-runtime-serve <node> <listen-endpoint> [--raw]");
            return std::process::ExitCode::from(2);
        }
    };
    let started = Node::start(&NodeConfig::new(node, &[listen.as_str()], &[])).and_then(|node| {
        let service = JsonService::new(
            Contract {
                name: "posture".into(),
                version: 1,
            },
            "configuration(arm, 3)",
            json!([0.0, 0.0, 0.0]),
            |v| {
                let ok = v
                    .as_array()
                    .is_some_and(|a| a.len() == 3 && a.iter().all(Value::is_number));
                if ok {
                    Ok(())
                } else {
                    Err(ServiceError::invalid_state(format!(
                        "a posture is 3 numbers, got {v}"
                    )))
                }
            },
        );
        let handle = node.serve("reference", "posture", service)?;
        if raw {
            raw_echo(&node)?;
        }
        Ok((node, handle))
    });
    match started {
        Ok((_node, handle)) => {
            println!("ready {}", handle.uri());
            let _ = std::io::stdout().flush();
            loop {
                std::thread::park();
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// The plain-Zenoh baseline: echo queries on `bench/echo`, bounce `bench/ping` to `bench/pong`.
fn raw_echo(node: &Node) -> Result<(), cb_runtime::node::NodeError> {
    let session = node.session().clone();
    let (tx, rx) = std::sync::mpsc::channel();
    node.spawn(async move {
        let setup = async {
            let queryable = session.declare_queryable("bench/echo").await?;
            let subscriber = session.declare_subscriber("bench/ping").await?;
            let publisher = session.declare_publisher("bench/pong").await?;
            Ok::<_, zenoh::Error>((queryable, subscriber, publisher))
        };
        let (queryable, subscriber, publisher) = match setup.await {
            Ok(parts) => {
                let _ = tx.send(Ok(()));
                parts
            }
            Err(e) => {
                let _ = tx.send(Err(e.to_string()));
                return;
            }
        };
        let echo = async {
            while let Ok(q) = queryable.recv_async().await {
                let payload = q
                    .payload()
                    .map(|p| p.to_bytes().into_owned())
                    .unwrap_or_default();
                let _ = q.reply(q.key_expr().clone(), payload).await;
            }
        };
        let bounce = async {
            while let Ok(sample) = subscriber.recv_async().await {
                let _ = publisher
                    .put(sample.payload().to_bytes().into_owned())
                    .await;
            }
        };
        tokio::join!(echo, bounce);
    });
    rx.recv()
        .map_err(|_| cb_runtime::node::NodeError::Closed)?
        .map_err(cb_runtime::node::NodeError::Zenoh)
}
