//! The schema store served over Zenoh: a second node lists, loads, saves and removes schemas, and
//! bad requests are refused with the reason while the store stays as it was.
//!
//! Hermetic: two nodes on a unix socket, multicast scouting off, every await under a timeout.

use std::sync::Arc;
use std::time::Duration;

use cb_actors::contract::ServiceKind;
use cb_actors::memory::{Action, Provenance, SCHEMA_VERSION, Schema, SchemaStore};
use cb_actors::memory_service::{StoreState, Stored, serve_store};
use cb_runtime::node::{Node, NodeConfig};
use cb_runtime::wire::{Operation, Uri};
use cb_services::learn::{LearnConfig, Table};
use serde_json::json;
use tokio::time::timeout;

const LIMIT: Duration = Duration::from_secs(10);

fn schema(name: &str) -> Schema {
    Schema {
        version: SCHEMA_VERSION,
        name: name.into(),
        state: Vec::new(),
        actions: vec![Action::Schema {
            name: "other".into(),
        }],
        goals: vec!["1".parse().unwrap()],
        references: Vec::new(),
        convergence: Default::default(),
        table: Table::new(1),
        placement: None,
        provenance: Provenance {
            robot: "dexter".into(),
            seed: 4,
            episodes: 2,
            config: LearnConfig::default(),
            transferred_from: None,
        },
    }
}

#[test]
fn another_node_lists_saves_and_removes_schemas_and_bad_requests_are_refused() {
    let dir = std::env::temp_dir().join(format!("cb-memsvc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let store = SchemaStore::open(&dir).unwrap();
    store.save(&schema("kept")).unwrap();
    std::fs::write(dir.join("torn.schema.json"), "{\"version\": 2, \"na").unwrap();
    let link = cb_testkit::socket("memsvc");
    let server = Arc::new(Node::start(&NodeConfig::new("mem", &[&link], &[])).unwrap());
    let _service = serve_store(&server, store.clone()).unwrap();
    let client = Node::start(&NodeConfig::new("cli", &[], &[&link])).unwrap();
    let uri = Uri::new("mem", ServiceKind::Memory.as_str(), "schemas").unwrap();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let call = |op: Operation| {
            let (client, uri) = (&client, &uri);
            async move { timeout(LIMIT, client.call(uri, op)).await.expect("in time") }
        };
        let state = |v: serde_json::Value| serde_json::from_value::<StoreState>(v).unwrap();
        // The store may take a moment to be routed to the client.
        let mut listed = None;
        for _ in 0..50 {
            if let Ok(v) = call(Operation::Get).await {
                listed = Some(state(v));
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let listed = listed.expect("the store answers");
        assert!(matches!(&listed.schemas["kept"], Stored::Schema(s) if **s == schema("kept")));
        assert!(matches!(&listed.schemas["torn"], Stored::Unreadable(_)));

        let saved = serde_json::to_value(schema("new")).unwrap();
        call(Operation::Update {
            patch: json!({ "save": saved }),
        })
        .await
        .unwrap();
        assert_eq!(store.load("new").unwrap(), schema("new"));

        for (bad, expected) in [
            (json!({ "remove": "absent" }), "no schema `absent`"),
            (json!({ "remove": "../x" }), "not a schema name"),
            (json!({ "save": { "name": "half" } }), "the store takes"),
            (json!({ "fetch": "kept" }), "the store takes"),
        ] {
            let err = call(Operation::Replace { state: bad.clone() })
                .await
                .unwrap_err()
                .to_string();
            assert!(err.contains(expected), "{bad}: {err}");
        }
        let mut wrong = schema("wrong");
        wrong.table = Table::new(3);
        let err = call(Operation::Update {
            patch: json!({ "save": wrong }),
        })
        .await
        .unwrap_err()
        .to_string();
        assert!(err.contains("3 actions but it defines 1"), "{err}");

        call(Operation::Update {
            patch: json!({ "remove": "new" }),
        })
        .await
        .unwrap();
        let after = state(call(Operation::Get).await.unwrap());
        let names: Vec<&str> = after.schemas.keys().map(String::as_str).collect();
        assert_eq!(names, ["kept", "torn"], "nothing stored was lost");
    });
    drop(client);
    let _ = std::fs::remove_dir_all(&dir);
}
