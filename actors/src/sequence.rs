//! Sequences: control laws run one after another. Each runs until it quiesces (its superior
//! controller converged, the others converged or without stimulus), or until its superior
//! controller loses its stimulus, or until its time limit (robot clock) runs out; then the next
//! one starts (the outcomes say which way each ended). A law that does not bind ends the sequence with its error.

use std::sync::Arc;
use std::time::Duration;

use cb_runtime::node::Node;
use cb_services::{ControlLaw, State};

use crate::contract::LawPhase;
use crate::law::{BindError, Cycle, LawConfig, LawRunner, phase_of};

/// How one step of a sequence ended.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// The law's predicates at the end (`X - 0 1`, most superior first).
    pub state: State,
    /// `Quiescent`, `Lost`, `Failed` (every controller past its restart limit), or `Running`
    /// when the time limit ran out first.
    pub phase: LawPhase,
    pub cycles: u64,
    /// Robot seconds the step took.
    pub duration: f64,
}

/// Runs `laws` in order, each for at most `limit` seconds of robot time (and at most ten times as
/// long in wall time, in case the robot's clock stops). Returns each step's outcome.
pub async fn run(
    node: &Arc<Node>,
    laws: &[ControlLaw],
    limit: f64,
    config: LawConfig,
) -> Result<Vec<Outcome>, BindError> {
    let mut outcomes = Vec::with_capacity(laws.len());
    for law in laws {
        let mut runner = LawRunner::bind(Arc::clone(node), law.clone(), config).await?;
        let started = tokio::time::Instant::now();
        let wall_limit = Duration::from_secs_f64((limit * 10.0).max(1.0));
        let mut first = None;
        let mut outcome = Outcome {
            state: State::default(),
            phase: LawPhase::Running,
            cycles: 0,
            duration: 0.0,
        };
        let mut ticks = tokio::time::interval(config.period);
        loop {
            ticks.tick().await;
            let cycle = runner.cycle().await;
            if runner.is_failed() {
                outcome.phase = LawPhase::Failed;
                break;
            }
            if let Cycle::Stepped(step) = cycle {
                let t = runner.time().unwrap_or(0.0);
                let t0 = *first.get_or_insert(t);
                outcome.state = step.state.clone();
                outcome.phase = phase_of(&step.state);
                outcome.cycles = runner.cycles();
                outcome.duration = t - t0;
                if outcome.phase != LawPhase::Running || t - t0 >= limit {
                    break;
                }
            }
            if started.elapsed() > wall_limit {
                break;
            }
        }
        runner.hold().await;
        outcomes.push(outcome);
    }
    Ok(outcomes)
}
