//! One request is one trace across nodes: the client's `cb.call` span and the service's
//! `cb.request` span carry the same trace id, as recorded in a Chrome trace file.

use std::time::Duration;

use cb_runtime::node::{JsonService, Node, NodeConfig};
use cb_runtime::telemetry::{TelemetryConfig, init};
use cb_runtime::wire::{Contract, Operation, TraceContext};
use serde_json::{Value, json};

#[test]
fn a_call_and_its_request_share_one_trace_id() {
    let dir = std::env::temp_dir().join(format!("cb-trace-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let trace_file = dir.join("trace.json");
    let guard = init(&TelemetryConfig {
        json: false,
        chrome_trace: Some(trace_file.clone()),
    })
    .unwrap();
    assert!(
        init(&TelemetryConfig::default()).is_err(),
        "a second subscriber is refused"
    );

    let link = cb_testkit::socket("tracing");
    let server = Node::start(&NodeConfig::new("tserver", &[&link], &[])).unwrap();
    let client = Node::start(&NodeConfig::new("tclient", &[], &[&link])).unwrap();
    let service = JsonService::new(
        Contract {
            name: "n".into(),
            version: 1,
        },
        "number",
        json!(1),
        |_| Ok(()),
    );
    let handle = server.serve("sensor", "n", service).unwrap();
    let trace = TraceContext::new_root();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        tokio::time::timeout(Duration::from_secs(10), async {
            // The queryable may take a moment to reach the client: retry until answered.
            loop {
                if client
                    .call_traced(handle.uri(), Operation::Get, trace)
                    .await
                    .is_ok()
                {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        })
        .await
        .expect("the service answers");
    });
    drop((handle, client, server));
    drop(guard);

    let events: Value = serde_json::from_slice(&std::fs::read(&trace_file).unwrap()).unwrap();
    let ids = |name: &str| -> Vec<String> {
        events
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["name"] == name)
            .filter_map(|e| e["args"]["trace_id"].as_str().map(str::to_string))
            .collect()
    };
    let expected = trace.trace_hex();
    assert!(
        ids("cb.call").contains(&expected),
        "client span missing: {:?}",
        ids("cb.call")
    );
    assert!(
        ids("cb.request").contains(&expected),
        "service span missing: {:?}",
        ids("cb.request")
    );
    let _ = std::fs::remove_dir_all(&dir);
}
