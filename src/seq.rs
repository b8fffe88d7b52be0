//! `cb seq`: control laws one after another, as the paper's sequence tab runs them. Each law is
//! served and cycled until it is quiescent or its superior controller loses its stimulus, then
//! the next starts; a law that fails, or does not bind, ends the sequence.

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use cb_actors::contract::{LawPhase, LawStatus};
use clap::Args;

use crate::live::{Net, bind, parse_law, print_status, runtime, serve_references};

#[derive(Debug, Args)]
pub struct SeqArgs {
    /// The laws, in order, each as `cb run` takes one (text or JSON).
    #[arg(required = true, value_name = "LAW")]
    laws: Vec<String>,
    /// The laws' names: the k-th is served as `cb/<node>/law/<name>.<k>`.
    #[arg(long, default_value = "seq")]
    name: String,
    /// This process's node name; the laws and the `--ref` references are served here.
    #[arg(long, default_value = "run")]
    node: String,
    /// A reference this process serves, `NAME=v1,v2,...`, written `<node>/NAME` in the laws
    /// (`run/NAME` by default). Its type is that of the feedback a law compares it with.
    #[arg(long = "ref", value_name = "NAME=VALUES", allow_hyphen_values = true)]
    refs: Vec<String>,
    /// Move on after this many seconds (wall clock) if a law has neither converged nor lost
    /// its stimulus.
    #[arg(long, value_name = "SECONDS", default_value_t = 30.0)]
    step_limit: f64,
    /// Print every n-th status of each law (and every change of phase).
    #[arg(long, default_value_t = 100)]
    every: u64,
    #[command(flatten)]
    net: Net,
}

/// How one step ended.
enum Ended {
    Quiescent,
    Lost,
    TimedOut,
    Failed(String),
    Interrupted,
}

/// `cb seq`.
pub fn seq(args: SeqArgs) -> Result<()> {
    anyhow::ensure!(
        args.step_limit > 0.0 && args.step_limit.is_finite(),
        "--step-limit must be seconds above zero"
    );
    let laws = args
        .laws
        .iter()
        .enumerate()
        .map(|(k, text)| parse_law(text).with_context(|| format!("law {}", k + 1)))
        .collect::<Result<Vec<_>>>()?;
    let node = Arc::new(args.net.client(&args.node)?);
    let rt = runtime()?;
    rt.block_on(async {
        let _refs = serve_references(&node, &args.node, &args.refs, &laws).await?;
        let mut ends = Vec::new();
        for (k, law) in laws.into_iter().enumerate() {
            let step = k + 1;
            println!("step {step}/{}", args.laws.len());
            let name = format!("{}.{step}", args.name);
            let law = bind(&node, &name, law)
                .await
                .with_context(|| format!("step {step}"))?;
            let (ended, last) = watch_step(law, &args).await;
            let state = last.map_or("?".to_string(), |s| s.state.to_string());
            let word = match &ended {
                Ended::Quiescent => "quiescent",
                Ended::Lost => "lost its stimulus",
                Ended::TimedOut => "timed out",
                Ended::Failed(_) => "failed",
                Ended::Interrupted => "interrupted",
            };
            println!("step {step}: {word}: state {state}");
            ends.push(word);
            match ended {
                Ended::Failed(e) => bail!("step {step} failed: {e}"),
                Ended::Interrupted => bail!("interrupted at step {step}"),
                _ => {}
            }
        }
        println!("sequence done: {}", ends.join(", "));
        Ok(())
    })
}

/// Watches one law until it is quiescent, loses its stimulus, fails, times out or Ctrl-C; then
/// stops it (its effectors hold).
async fn watch_step(mut law: cb_actors::Law, args: &SeqArgs) -> (Ended, Option<LawStatus>) {
    let limit = tokio::time::sleep(Duration::from_secs_f64(args.step_limit));
    tokio::pin!(limit);
    let mut last: Option<LawStatus> = None;
    let ended = loop {
        let next = tokio::select! {
            s = law.next_status() => s,
            _ = &mut limit => break Ended::TimedOut,
            _ = tokio::signal::ctrl_c() => break Ended::Interrupted,
        };
        let Some(status) = next else {
            break Ended::Failed("the law ended".into());
        };
        if status.cycle % args.every.max(1) == 0
            || last.as_ref().is_none_or(|l| l.phase != status.phase)
        {
            print_status(&status, last.as_ref());
        }
        let phase = status.phase;
        let error = status.error.clone();
        last = Some(status);
        match phase {
            LawPhase::Quiescent => break Ended::Quiescent,
            LawPhase::Lost => break Ended::Lost,
            LawPhase::Failed => break Ended::Failed(error.unwrap_or_default()),
            LawPhase::Stopped => break Ended::Failed("stopped from outside".into()),
            LawPhase::Starting | LawPhase::Running => {}
        }
    };
    law.stop().await;
    (ended, last)
}
