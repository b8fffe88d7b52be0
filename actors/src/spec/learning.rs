//! A spec's learning parameters and how its runs are judged (`[learning]` and `[judge]` in
//! `docs/SCHEMA_SPEC.md`).

use std::collections::BTreeMap;

use cb_services::learn::{Algorithm, Epsilon, LearnConfig, LearnError};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlgorithmSpec {
    Q,
    Sarsa,
    Model,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearningSpec {
    pub algorithm: AlgorithmSpec,
    /// The step size (with `averaging`, its floor).
    pub alpha: f64,
    /// Step sizes `max(alpha, 1/visits)`: sample averages first.
    pub averaging: bool,
    /// The value of an action not yet tried.
    pub initial: f64,
    pub gamma: f64,
    pub lambda: f64,
    /// Exploration at the first episode, falling linearly to `epsilon_end` at the last.
    pub epsilon: f64,
    pub epsilon_end: f64,
    /// The model learner's exploration bonus (`algorithm = "model"`).
    pub bonus: f64,
    /// The model learner takes the chance of a dead end from all the actions that met one in
    /// a state, as a fact of the episode (`algorithm = "model"`).
    pub share_dead_ends: bool,
    /// Learning episodes per run.
    pub episodes: usize,
    /// Independent runs (seeds `first_seed..first_seed + seeds`).
    pub seeds: u64,
    pub first_seed: u64,
    /// Greedy evaluation episodes after each learning episode.
    pub evaluations: u64,
}

impl Default for LearningSpec {
    fn default() -> Self {
        Self {
            algorithm: AlgorithmSpec::Q,
            alpha: 0.2,
            averaging: true,
            initial: 0.0,
            gamma: 0.8,
            lambda: 0.7,
            epsilon: 0.5,
            epsilon_end: 0.1,
            bonus: 0.0,
            share_dead_ends: false,
            episodes: 40,
            seeds: 20,
            first_seed: 0,
            evaluations: 2,
        }
    }
}

impl LearningSpec {
    /// The learner's settings (checked).
    pub fn config(&self) -> Result<LearnConfig, LearnError> {
        let config = LearnConfig {
            algorithm: match self.algorithm {
                AlgorithmSpec::Q => Algorithm::QLearning,
                AlgorithmSpec::Sarsa => Algorithm::Sarsa,
                AlgorithmSpec::Model => Algorithm::Model,
            },
            alpha: self.alpha,
            averaging: self.averaging,
            initial: self.initial,
            gamma: self.gamma,
            lambda: self.lambda,
            epsilon: Epsilon {
                start: self.epsilon,
                end: self.epsilon_end,
                episodes: u32::try_from(self.episodes).unwrap_or(u32::MAX),
            },
            bonus: self.bonus,
            share_dead_ends: self.share_dead_ends,
        };
        config.check()?;
        Ok(config)
    }
}

/// How a run's greedy policy is judged optimal, for the episodes-to-optimal figures: against
/// the policy known to be optimal (`optimal`: the action to take in each listed state), or
/// else against the optimal values of the model a long run of `reference_episodes` defines.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JudgeSpec {
    pub optimal: BTreeMap<String, String>,
    pub reference_episodes: usize,
}

impl Default for JudgeSpec {
    fn default() -> Self {
        Self {
            optimal: BTreeMap::new(),
            reference_episodes: 400,
        }
    }
}
