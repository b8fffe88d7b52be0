//! `cb learn --on NODE`: a learning run on another node's learner (`cb sim ... --store DIR`
//! serves one), watched from here through its notifications.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use cb_actors::contract::ServiceKind;
use cb_actors::spec::SchemaSpec;
use cb_runtime::wire::{Operation, Uri};
use cb_sim::learner::{MANAGER, RunPhase, RunStatus};
use cb_sim::learning::summary;

use crate::live::{Net, runtime};

/// Starts `spec` on `on`'s learner as the run named after its schema, prints its progress, and
/// returns when it is done (its schema in that node's store), failed or stopped; Ctrl-C stops it.
pub fn learn_on(net: &Net, on: &str, spec: &SchemaSpec, direct: bool) -> Result<()> {
    let node = Arc::new(net.client("learn")?);
    let manager = Uri::new(on, ServiceKind::Manager.as_str(), MANAGER)
        .with_context(|| format!("--on `{on}`: not a node name"))?;
    let run = Uri::new(on, ServiceKind::Learner.as_str(), &spec.name)?;
    runtime()?.block_on(async {
        let deadline = Instant::now() + Duration::from_secs(10);
        while node.call(&manager, Operation::Get).await.is_err() {
            if Instant::now() > deadline {
                bail!("no learner answers at {manager} (`cb sim <robot> --store DIR` serves one)");
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let statuses = node.subscribe(&run).await?;
        let start =
            serde_json::json!({"start": {"run": spec.name, "spec": spec, "direct": direct}});
        node.call(&manager, Operation::Update { patch: start })
            .await
            .with_context(|| format!("{manager} did not start the run"))?;
        println!("learning {} on `{on}` as {run}; Ctrl-C stops it", spec.name);
        let mut printed = Instant::now();
        let mut stopping = false;
        let last = loop {
            let next = tokio::select! {
                n = statuses.next() => n,
                _ = tokio::signal::ctrl_c(), if !stopping => {
                    stopping = true;
                    let stop = serde_json::json!({"stop": spec.name});
                    node.call(&manager, Operation::Update { patch: stop }).await?;
                    continue;
                }
            };
            let Some(note) = next else {
                bail!("{run} went away");
            };
            let status: RunStatus = match serde_json::from_value(note.state) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("skipping a status that does not decode: {e}");
                    continue;
                }
            };
            if matches!(status.phase, RunPhase::Judging | RunPhase::Learning) {
                if printed.elapsed() >= Duration::from_secs(1) {
                    printed = Instant::now();
                    println!(
                        "  seed {} episode {}/{}: greedy return {}; {} of {} episodes",
                        status.seed,
                        status.episode,
                        status.episodes,
                        status
                            .returns
                            .last()
                            .map_or("-".to_string(), |r| format!("{r:.2}")),
                        status.done,
                        status.seeds * status.episodes as u64
                    );
                }
                continue;
            }
            break status;
        };
        match last.phase {
            RunPhase::Done => {
                println!("{}", summary(&last.to_optimal));
                let policy: Vec<String> = last
                    .policy
                    .iter()
                    .map(|(s, a)| format!("{s} -> {a}"))
                    .collect();
                println!("greedy policy: {}", policy.join(", "));
                println!(
                    "saved {} in the store of `{on}`",
                    last.saved.as_deref().unwrap_or("?")
                );
                Ok(())
            }
            RunPhase::Stopped => bail!("the run was stopped"),
            _ => bail!(
                "the run failed: {}",
                last.error.unwrap_or_else(|| "no reason given".into())
            ),
        }
    })
}
