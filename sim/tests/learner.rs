//! The learner as a service: a client starts a run of a schema spec on a node, watches its
//! progress in its notifications, finds the schema in the store; bad requests are refused at
//! once and the learner goes on serving; a run can be stopped.
//!
//! Hermetic: a node on a unix socket and a client connected to it, multicast scouting off,
//! every await under a timeout.

use std::sync::Arc;
use std::time::Duration;

use cb_actors::memory::SchemaStore;
use cb_actors::spec::SchemaSpec;
use cb_runtime::node::{Node, NodeConfig, NodeError};
use cb_runtime::wire::{ErrorCode, Operation, Uri};
use cb_sim::learner::{LearnerState, RunPhase, RunStatus, serve_learner};
use cb_testkit::{bounded, socket};
use serde_json::{Value, json};

const LIMIT: Duration = Duration::from_secs(60);

fn spec(episodes: usize, seeds: u64) -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../specs/searchtrack.toml");
    let mut spec = SchemaSpec::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap();
    spec.learning.episodes = episodes;
    spec.learning.seeds = seeds;
    spec.learning.evaluations = 1;
    serde_json::to_value(spec).unwrap()
}

fn refused(result: Result<Value, NodeError>) -> String {
    match result {
        Err(NodeError::Remote { error, .. }) => {
            assert_eq!(error.code, ErrorCode::InvalidState, "{error:?}");
            error.message
        }
        other => panic!("not refused: {other:?}"),
    }
}

#[test]
fn a_client_learns_a_spec_on_the_network_and_finds_it_in_the_store() {
    let link = socket("learner");
    let dir = std::env::temp_dir().join(format!("cb-learner-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let host = Arc::new(Node::start(&NodeConfig::new("lab", &[&link], &[])).unwrap());
    let _learner = serve_learner(&host, dir.clone(), Vec::new()).unwrap();
    let client = Node::start(&NodeConfig::new("desk", &[], &[&link])).unwrap();
    let manager = Uri::new("lab", "manager", "learning").unwrap();
    let run = Uri::new("lab", "learner", "first").unwrap();
    bounded(LIMIT, "a learning run through the learner service", async {
        // The manager answers once the link is up.
        while client.call(&manager, Operation::Get).await.is_err() {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let statuses = client.subscribe(&run).await.unwrap();
        let start = json!({"start": {"run": "first", "spec": spec(8, 2)}});
        client
            .call(&manager, Operation::Update { patch: start })
            .await
            .unwrap();
        let mut seen_learning = false;
        let done = loop {
            let note = statuses.next().await.expect("the run publishes");
            let status: RunStatus = serde_json::from_value(note.state).unwrap();
            match status.phase {
                RunPhase::Learning => seen_learning = true,
                RunPhase::Done => break status,
                other => panic!("the run went {other:?}: {:?}", status.error),
            }
        };
        assert!(seen_learning, "progress is published while it learns");
        assert_eq!(done.saved.as_deref(), Some("searchtrack"));
        assert_eq!(done.done, 16);
        assert_eq!(done.to_optimal.len(), 2);
        assert_eq!(done.returns.len(), 8);
        assert_eq!(
            done.policy.get("-").map(String::as_str),
            Some("search"),
            "{:?}",
            done.policy
        );
        let schema = SchemaStore::open(&dir)
            .unwrap()
            .load("searchtrack")
            .unwrap();
        assert_eq!(schema.provenance.episodes, 8);
        // The run stays readable, and the learner lists it.
        let status: RunStatus =
            serde_json::from_value(client.call(&run, Operation::Get).await.unwrap()).unwrap();
        assert_eq!(status.phase, RunPhase::Done);
        let listing: LearnerState =
            serde_json::from_value(client.call(&manager, Operation::Get).await.unwrap()).unwrap();
        assert_eq!(listing.runs["first"].phase, RunPhase::Done);

        // The stored schema's greedy policy, run on fresh episodes through the learner.
        let trial = Uri::new("lab", "learner", "trial").unwrap();
        let trials = client.subscribe(&trial).await.unwrap();
        let evaluate = json!({"evaluate": {"run": "trial", "schema": "searchtrack", "episodes": 3, "direct": true}});
        client
            .call(&manager, Operation::Update { patch: evaluate })
            .await
            .unwrap();
        let evaluated = loop {
            let note = trials.next().await.expect("the evaluation publishes");
            let status: RunStatus = serde_json::from_value(note.state).unwrap();
            match status.phase {
                RunPhase::Evaluating => {}
                RunPhase::Done => break status,
                other => panic!("the evaluation went {other:?}: {:?}", status.error),
            }
        };
        let e = evaluated
            .evaluation
            .expect("an evaluation says how it went");
        assert_eq!((e.episodes, e.done), (3, 3));
        assert!(e.reached <= 3);
        assert_eq!(evaluated.saved, None, "an evaluation learns nothing");

        // Bad requests are refused at once, with the reason, and the learner goes on.
        let start = |run: &str, spec: Value| Operation::Update {
            patch: json!({"start": {"run": run, "spec": spec}}),
        };
        let mut unknown = spec(8, 1);
        unknown["state"] = json!(["hooke(nose.red, centre, head)"]);
        let mut reachgrab = spec(8, 1);
        reachgrab["name"] = json!("rg");
        reachgrab["schemas"] = json!(["nothing_stored"]);
        reachgrab["goals"] = json!(["*1"]);
        reachgrab["judge"] = json!({});
        for (op, expected) in [
            (start("bad name!", spec(8, 1)), "run `bad name!`"),
            (start("x", unknown), "no resource `nose.red` on dexter"),
            (start("y", json!({"name": "z"})), "the learner takes"),
            (start("w", reachgrab), "uses `nothing_stored`"),
            (
                Operation::Update {
                    patch: json!({"stop": "nobody"}),
                },
                "no run `nobody`",
            ),
            (Operation::Update { patch: json!(7) }, "the learner takes"),
            (
                Operation::Update {
                    patch: json!({"evaluate": {"run": "e", "schema": "nothing_stored"}}),
                },
                "schema `nothing_stored`",
            ),
            (
                Operation::Update {
                    patch: json!({"evaluate": {"run": "e", "schema": "searchtrack", "episodes": 0}}),
                },
                "1 to 1000 episodes",
            ),
        ] {
            let message = refused(client.call(&manager, op).await);
            assert!(message.contains(expected), "{message}");
        }
        let err = client.call(&manager, Operation::Drop).await.unwrap_err();
        assert!(
            matches!(err, NodeError::Remote { ref error, .. } if error.code == ErrorCode::Forbidden),
            "{err}"
        );

        // A long run, stopped.
        let long = Uri::new("lab", "learner", "long").unwrap();
        let statuses = client.subscribe(&long).await.unwrap();
        client
            .call(&manager, start("long", spec(2000, 20)))
            .await
            .unwrap();
        let again = refused(client.call(&manager, start("long", spec(8, 1))).await);
        assert!(again.contains("still running"), "{again}");
        client
            .call(
                &manager,
                Operation::Update {
                    patch: json!({"stop": "long"}),
                },
            )
            .await
            .unwrap();
        let stopped = loop {
            let note = statuses.next().await.expect("the run publishes");
            let status: RunStatus = serde_json::from_value(note.state).unwrap();
            if status.phase != RunPhase::Learning {
                break status;
            }
        };
        assert_eq!(stopped.phase, RunPhase::Stopped);
        assert!(stopped.done < 40_000);
    });
    let _ = std::fs::remove_dir_all(&dir);
}
