//! `cb-runtime-serve <node> <listen-endpoint>`: serves one JSON state service, `posture` (three
//! finite numbers, contract `posture` v1), at `cb/<node>/reference/posture` until killed.
//!
//! A minimal peer for clients in other languages and for tests across processes. It prints
//! `ready <uri>` on standard output once the service is declared.

use std::io::Write;

use cb_runtime::node::{JsonService, Node, NodeConfig};
use cb_runtime::wire::Contract;
use serde_json::{Value, json};

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [node, listen] = args.as_slice() else {
        eprintln!("usage: cb-runtime-serve <node> <listen-endpoint>");
        return std::process::ExitCode::from(2);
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
                    Err(format!("a posture is 3 numbers, got {v}"))
                }
            },
        );
        let handle = node.serve("reference", "posture", service)?;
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
