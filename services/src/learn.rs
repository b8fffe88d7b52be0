//! Reinforcement learning over control-basis states (the paper's developmental assembler, III.D).
//!
//! The state is the tuple of predicates of a chosen set of controllers ([`State`]); an action is
//! an index into a fixed action space (primitives, compositions, stored schemas — what they are
//! is the caller's). [`Learner`] keeps a table of action values and learns it with one-step
//! Q-learning, SARSA(lambda) with replacing traces, or as the optimal values of the model its
//! counts define (`model`), acting epsilon-greedily on a schedule.
//!
//! An episode ends in one of two ways, kept apart: **terminated** (a goal or dead-end state: the
//! value beyond it is zero) or **truncated** (a time limit: the value beyond it is bootstrapped
//! from the state reached, as if the episode went on). All randomness comes from one seeded
//! ChaCha stream, and ties between equal values break toward the lowest action index, so a run
//! repeats bit for bit for a seed.
//!
//! A learned table also gives its schema's own predicate, from the convergence of its value
//! ([`convergence`]).

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::predicate::State;

pub mod convergence;
mod model;
pub use convergence::Convergence;
pub use model::{MODEL_SWEEPS, MODEL_TOLERANCE, SHARING_REFUSED_AT};

/// Which update rule.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Algorithm {
    /// One-step Q-learning (off-policy: bootstraps from the greedy value).
    #[default]
    QLearning,
    /// SARSA(lambda) with replacing eligibility traces (on-policy).
    Sarsa,
    /// Certainty equivalence: after every step the values are the optimal values of the model
    /// the experience so far defines (each action's observed next states at their observed
    /// frequencies, its mean observed reward, nothing beyond a terminal state), by value
    /// iteration warm-started from the last values. No step size: an outcome seen once counts
    /// once however long ago, so estimates do not wobble with the latest outcomes, and a state
    /// every action of which loops back to it takes its true value (never reaching a goal) as
    /// soon as each action has been tried there, whatever `initial` is.
    Model,
}

/// Exploration: epsilon falls linearly from `start` to `end` over `episodes` episodes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Epsilon {
    pub start: f64,
    pub end: f64,
    pub episodes: u32,
}

impl Epsilon {
    /// Epsilon in episode `n` (counting from 0).
    pub fn at(&self, n: u64) -> f64 {
        if self.episodes == 0 || n >= u64::from(self.episodes) {
            return self.end;
        }
        let f = n as f64 / f64::from(self.episodes);
        self.start + (self.end - self.start) * f
    }
}

/// Learning parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnConfig {
    pub algorithm: Algorithm,
    /// Step size, in (0, 1]; with `averaging`, the floor of the step size.
    pub alpha: f64,
    /// The step size of a state-action pair visited `n` times is `max(alpha, 1/n)`: its first
    /// estimates are sample averages (steady from the first visits, however stochastic the
    /// outcomes), and later ones track change at `alpha`.
    pub averaging: bool,
    /// The value of an action not yet taken in a state. Above what can be had (the goal's
    /// reward), it is optimism: each action gets tried once wherever the greedy policy goes,
    /// rare states included, and with `averaging` that first try replaces it outright.
    pub initial: f64,
    /// Discount, in [0, 1].
    pub gamma: f64,
    /// Trace decay for SARSA(lambda), in [0, 1] (unused by the others).
    pub lambda: f64,
    pub epsilon: Epsilon,
    /// [`Algorithm::Model`]'s exploration bonus: the learner acts on values optimistic by
    /// `bonus / sqrt(n)` for an action taken `n` times, carried back through the model (an
    /// action never taken in a state is taken before any other there). 0: plain
    /// epsilon-greedy on the model's values.
    #[serde(default)]
    pub bonus: f64,
    /// [`Algorithm::Model`]: where several actions of a state have led to dead ends (states
    /// nothing gets out of), their chance of one is taken from their counts together, as a
    /// fact of the episode rather than of the action, while the counts agree (as
    /// `learn/model.rs` says).
    #[serde(default)]
    pub share_dead_ends: bool,
}

impl Default for LearnConfig {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::QLearning,
            alpha: 0.5,
            averaging: false,
            initial: 0.0,
            gamma: 0.9,
            lambda: 0.7,
            epsilon: Epsilon {
                start: 0.3,
                end: 0.05,
                episodes: 20,
            },
            bonus: 0.0,
            share_dead_ends: false,
        }
    }
}

/// Why a learner could not be made.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LearnError {
    #[error("{name} must be in {range}, got {value}")]
    Parameter {
        name: &'static str,
        range: &'static str,
        value: f64,
    },
    #[error("{setting} applies only to the model learner (algorithm \"model\")")]
    ModelOnly { setting: &'static str },
    #[error("the action space is empty")]
    NoActions,
    #[error("action {action} is outside the action space of {actions}")]
    Action { action: usize, actions: usize },
}

impl LearnConfig {
    pub fn check(&self) -> Result<(), LearnError> {
        let within = |name, range, value: f64, ok: bool| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(LearnError::Parameter { name, range, value })
            }
        };
        within(
            "alpha",
            "(0, 1]",
            self.alpha,
            self.alpha > 0.0 && self.alpha <= 1.0,
        )?;
        within(
            "gamma",
            "[0, 1]",
            self.gamma,
            (0.0..=1.0).contains(&self.gamma),
        )?;
        within(
            "lambda",
            "[0, 1]",
            self.lambda,
            (0.0..=1.0).contains(&self.lambda),
        )?;
        let e = &self.epsilon;
        within(
            "epsilon start",
            "[0, 1]",
            e.start,
            (0.0..=1.0).contains(&e.start),
        )?;
        within("epsilon end", "[0, 1]", e.end, (0.0..=1.0).contains(&e.end))?;
        within(
            "initial",
            "(-1e6, 1e6)",
            self.initial,
            self.initial.abs() < 1e6,
        )?;
        within(
            "bonus",
            "[0, 1e6)",
            self.bonus,
            (0.0..1e6).contains(&self.bonus),
        )?;
        if self.share_dead_ends && self.algorithm != Algorithm::Model {
            return Err(LearnError::ModelOnly {
                setting: "sharing dead ends",
            });
        }
        Ok(())
    }
}

/// How a step ended the episode, if it did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum End {
    /// The episode goes on.
    Continue,
    /// A terminal state: nothing follows it.
    Terminated,
    /// Cut off by a limit: the state reached still has its value.
    Truncated,
}

/// Action values and transition counts, by state.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Table {
    pub actions: usize,
    /// Each state's action values (absent: all `initial`).
    pub values: BTreeMap<State, Vec<f64>>,
    /// The value of an action never updated.
    #[serde(default)]
    pub initial: f64,
    /// How often each `(state, action)` led to each next state.
    pub transitions: BTreeMap<State, BTreeMap<usize, BTreeMap<State, u64>>>,
}

impl Table {
    pub fn new(actions: usize) -> Self {
        Self {
            actions,
            ..Self::default()
        }
    }

    pub fn q(&self, s: &State, a: usize) -> f64 {
        self.values.get(s).map_or(self.initial, |v| v[a])
    }

    fn q_mut(&mut self, s: &State, a: usize) -> &mut f64 {
        let (n, initial) = (self.actions, self.initial);
        &mut self
            .values
            .entry(s.clone())
            .or_insert_with(|| vec![initial; n])[a]
    }

    /// The best action in `s` among `allowed` (lowest index on ties); `None` if none is allowed.
    pub fn greedy(&self, s: &State, allowed: &[usize]) -> Option<usize> {
        allowed
            .iter()
            .copied()
            .fold(None, |best: Option<usize>, a| match best {
                Some(b) if self.q(s, b) >= self.q(s, a) => Some(b),
                _ => Some(a),
            })
    }

    /// `max_a Q(s, a)` over `allowed` (0 when none is allowed).
    pub fn max(&self, s: &State, allowed: &[usize]) -> f64 {
        self.greedy(s, allowed).map_or(0.0, |a| self.q(s, a))
    }

    /// How many times `a` was taken in `s`.
    pub fn visits(&self, s: &State, a: usize) -> u64 {
        self.transitions
            .get(s)
            .and_then(|m| m.get(&a))
            .map_or(0, |next| next.values().sum())
    }

    /// The probability of each next state after `a` in `s`, from the counts.
    pub fn outcomes(&self, s: &State, a: usize) -> Vec<(State, f64)> {
        let Some(next) = self.transitions.get(s).and_then(|m| m.get(&a)) else {
            return Vec::new();
        };
        let total: u64 = next.values().sum();
        next.iter()
            .map(|(n, c)| (n.clone(), *c as f64 / total as f64))
            .collect()
    }

    fn count(&mut self, s: &State, a: usize, next: &State) {
        *self
            .transitions
            .entry(s.clone())
            .or_default()
            .entry(a)
            .or_default()
            .entry(next.clone())
            .or_default() += 1;
    }
}

/// A tabular learner (see the module documentation).
#[derive(Clone, Debug)]
pub struct Learner {
    config: LearnConfig,
    table: Table,
    rng: ChaCha8Rng,
    episode: u64,
    /// The state and action of the step in progress.
    current: Option<(State, usize)>,
    /// SARSA(lambda)'s eligibility traces.
    traces: BTreeMap<(State, usize), f64>,
    /// The model's rewards: their sum over each `(state, action)`'s visits, in the order they
    /// came (what the model's mean rewards are, bit for bit, where nothing is shared)...
    rewards: BTreeMap<(State, usize), f64>,
    /// ...and over those that led to each next state (what sharing dead ends reweighs).
    outcome_rewards: BTreeMap<(State, usize), BTreeMap<State, f64>>,
    /// The model's terminal states: those an episode was seen to terminate in.
    terminal: std::collections::BTreeSet<State>,
    /// The model's values with the exploration bonus, which the learner acts on.
    optimistic: BTreeMap<State, Vec<f64>>,
}

impl Learner {
    pub fn new(actions: usize, config: LearnConfig, seed: u64) -> Result<Self, LearnError> {
        config.check()?;
        if actions == 0 {
            return Err(LearnError::NoActions);
        }
        Ok(Self {
            config,
            table: Table {
                initial: config.initial,
                ..Table::new(actions)
            },
            rng: ChaCha8Rng::seed_from_u64(seed),
            episode: 0,
            current: None,
            traces: BTreeMap::new(),
            rewards: BTreeMap::new(),
            outcome_rewards: BTreeMap::new(),
            terminal: std::collections::BTreeSet::new(),
            optimistic: BTreeMap::new(),
        })
    }

    /// A learner that continues from a stored table. (A table keeps no rewards, so the model
    /// learner counts the stored transitions' rewards as 0: continue it from its own runs.)
    pub fn with_table(table: Table, config: LearnConfig, seed: u64) -> Result<Self, LearnError> {
        let mut l = Self::new(table.actions, config, seed)?;
        l.table = table;
        Ok(l)
    }

    pub fn table(&self) -> &Table {
        &self.table
    }

    pub fn into_table(self) -> Table {
        self.table
    }

    pub fn config(&self) -> &LearnConfig {
        &self.config
    }

    /// Episodes ended so far.
    pub fn episodes(&self) -> u64 {
        self.episode
    }

    fn check_allowed(&self, allowed: &[usize]) -> Result<(), LearnError> {
        match allowed.iter().find(|&&a| a >= self.table.actions) {
            Some(&action) => Err(LearnError::Action {
                action,
                actions: self.table.actions,
            }),
            None => Ok(()),
        }
    }

    /// Epsilon-greedy among `allowed` (all actions when empty).
    fn choose(&mut self, s: &State, allowed: &[usize]) -> usize {
        let all: Vec<usize>;
        let allowed = if allowed.is_empty() {
            all = (0..self.table.actions).collect();
            &all
        } else {
            allowed
        };
        let epsilon = self.config.epsilon.at(self.episode);
        if self.rng.r#gen::<f64>() < epsilon {
            allowed[self.rng.gen_range(0..allowed.len())]
        } else if self.config.algorithm == Algorithm::Model && self.config.bonus > 0.0 {
            // Untried first, then the most optimistic (lowest index on ties).
            let untried = allowed
                .iter()
                .copied()
                .find(|&a| self.table.visits(s, a) == 0);
            untried.unwrap_or_else(|| {
                let q = |a: usize| self.optimistic.get(s).map_or(f64::NEG_INFINITY, |v| v[a]);
                allowed
                    .iter()
                    .copied()
                    .fold(allowed[0], |b, a| if q(a) > q(b) { a } else { b })
            })
        } else {
            self.table.greedy(s, allowed).expect("allowed is not empty")
        }
    }

    /// Starts an episode in `s`: returns the first action.
    pub fn begin(&mut self, s: &State, allowed: &[usize]) -> Result<usize, LearnError> {
        self.check_allowed(allowed)?;
        self.traces.clear();
        let a = self.choose(s, allowed);
        self.current = Some((s.clone(), a));
        Ok(a)
    }

    /// Takes the outcome of the current action: `reward`, the state reached, and whether the
    /// episode ended. Returns the next action when it goes on. `allowed` are the actions
    /// permitted in `next` (all when empty).
    ///
    /// # Panics
    /// If no episode is in progress (call [`begin`](Self::begin) first).
    pub fn observe(
        &mut self,
        reward: f64,
        next: &State,
        end: End,
        allowed: &[usize],
    ) -> Result<Option<usize>, LearnError> {
        self.check_allowed(allowed)?;
        let (s, a) = self
            .current
            .take()
            .expect("observe follows begin or a previous observe that went on");
        self.table.count(&s, a, next);
        let all: Vec<usize> = (0..self.table.actions).collect();
        let next_allowed = if allowed.is_empty() { &all } else { allowed };
        let c = self.config;
        let next_action = match end {
            End::Continue => Some(self.choose(next, allowed)),
            _ => None,
        };
        if c.algorithm == Algorithm::Model {
            *self.rewards.entry((s.clone(), a)).or_default() += reward;
            *self
                .outcome_rewards
                .entry((s.clone(), a))
                .or_default()
                .entry(next.clone())
                .or_default() += reward;
            if end == End::Terminated {
                self.terminal.insert(next.clone());
            }
            self.solve_model();
            return Ok(self.next(next, next_action));
        }
        let beyond = match (end, c.algorithm) {
            (End::Terminated, _) => 0.0,
            (_, Algorithm::QLearning) => self.table.max(next, next_allowed),
            (End::Continue, Algorithm::Sarsa) => {
                self.table.q(next, next_action.expect("chosen above"))
            }
            // Truncated: bootstrap from the greedy value, the policy's best estimate.
            (End::Truncated, Algorithm::Sarsa) => self.table.max(next, next_allowed),
            (_, Algorithm::Model) => unreachable!("the model is solved above"),
        };
        let delta = reward + c.gamma * beyond - self.table.q(&s, a);
        let step = |table: &Table, s: &State, a: usize| {
            if c.averaging {
                c.alpha.max(1.0 / table.visits(s, a).max(1) as f64)
            } else {
                c.alpha
            }
        };
        match c.algorithm {
            Algorithm::QLearning => {
                let alpha = step(&self.table, &s, a);
                *self.table.q_mut(&s, a) += alpha * delta;
            }
            Algorithm::Model => unreachable!("the model is solved above"),
            Algorithm::Sarsa => {
                // Replacing traces: the pair just taken is fully eligible.
                self.traces.insert((s.clone(), a), 1.0);
                let decay = c.gamma * c.lambda;
                let mut fresh = BTreeMap::new();
                for ((ts, ta), e) in std::mem::take(&mut self.traces) {
                    let alpha = step(&self.table, &ts, ta);
                    *self.table.q_mut(&ts, ta) += alpha * delta * e;
                    let e = e * decay;
                    if e > 1e-6 {
                        fresh.insert((ts, ta), e);
                    }
                }
                self.traces = fresh;
            }
        }
        Ok(self.next(next, next_action))
    }

    /// Goes on with `action` in `next`, or ends the episode.
    fn next(&mut self, next: &State, action: Option<usize>) -> Option<usize> {
        match action {
            Some(a) => self.current = Some((next.clone(), a)),
            None => {
                self.episode += 1;
                self.traces.clear();
            }
        }
        action
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(s: &str) -> State {
        State::try_from(s.to_string()).unwrap()
    }

    /// A corridor of five states `X-`, `-0`, ... : action 1 moves right, action 0 left; the right
    /// end is the goal (reward 1, terminated); each step costs 0.05 (so untried actions look
    /// better than tried ones); 20 steps at most (truncated).
    fn corridor(config: LearnConfig, seed: u64, episodes: usize) -> (Learner, Vec<usize>) {
        let names = ["X-", "-0", "00", "01", "11"];
        let mut learner = Learner::new(2, config, seed).unwrap();
        let mut lengths = Vec::new();
        for _ in 0..episodes {
            let mut pos = 0usize;
            let mut a = learner.begin(&state(names[pos]), &[]).unwrap();
            let mut steps = 0;
            loop {
                pos = if a == 1 {
                    (pos + 1).min(4)
                } else {
                    pos.saturating_sub(1)
                };
                steps += 1;
                let (reward, end) = if pos == 4 {
                    (0.95, End::Terminated)
                } else if steps >= 20 {
                    (-0.05, End::Truncated)
                } else {
                    (-0.05, End::Continue)
                };
                match learner
                    .observe(reward, &state(names[pos]), end, &[])
                    .unwrap()
                {
                    Some(next) => a = next,
                    None => break,
                }
            }
            lengths.push(steps);
        }
        (learner, lengths)
    }

    #[test]
    fn both_algorithms_learn_the_corridor() {
        for algorithm in [Algorithm::QLearning, Algorithm::Sarsa] {
            let config = LearnConfig {
                algorithm,
                ..LearnConfig::default()
            };
            let (learner, _) = corridor(config, 1, 60);
            for s in ["X-", "-0", "00", "01"] {
                assert_eq!(
                    learner.table().greedy(&state(s), &[0, 1]),
                    Some(1),
                    "{algorithm:?} {s}"
                );
            }
            // The start's value: three steps' cost, then the goal four steps out.
            let expected = -0.05 * (1.0 + 0.9 + 0.81) + 0.9f64.powi(3) * 0.95;
            let v = learner.table().max(&state("X-"), &[0, 1]);
            assert!(
                (v - expected).abs() < 0.05,
                "{algorithm:?}: {v} vs {expected}"
            );
        }
    }

    #[test]
    fn the_model_learner_learns_the_corridor_exactly() {
        for bonus in [0.0, 0.5] {
            let config = LearnConfig {
                algorithm: Algorithm::Model,
                bonus,
                ..LearnConfig::default()
            };
            let (learner, _) = corridor(config, 1, 40);
            for s in ["X-", "-0", "00", "01"] {
                assert_eq!(learner.table().greedy(&state(s), &[0, 1]), Some(1), "{s}");
            }
            // The model is deterministic, so its values are the exact ones.
            let expected = -0.05 * (1.0 + 0.9 + 0.81) + 0.9f64.powi(3) * 0.95;
            let v = learner.table().max(&state("X-"), &[0, 1]);
            assert!(
                (v - expected).abs() < 1e-6,
                "bonus {bonus}: {v} vs {expected}"
            );
        }
    }

    /// A state every action of which loops back to it is worth never reaching a goal,
    /// `step / (1 - gamma)`, as soon as each action has been tried there: even with optimistic
    /// initial values, which running estimates take many visits to unlearn.
    #[test]
    fn the_model_values_a_dead_end_at_once() {
        let config = LearnConfig {
            algorithm: Algorithm::Model,
            initial: 1.0,
            bonus: 0.5,
            epsilon: GREEDY,
            ..LearnConfig::default()
        };
        let mut l = Learner::new(3, config, 0).unwrap();
        let stuck = state("1-");
        let mut a = l.begin(&stuck, &[]).unwrap();
        let mut tried = Vec::new();
        for _ in 0..3 {
            tried.push(a);
            a = l
                .observe(-0.1, &stuck, End::Continue, &[])
                .unwrap()
                .unwrap();
        }
        tried.sort_unstable();
        assert_eq!(tried, [0, 1, 2], "each untried action first");
        for a in 0..3 {
            assert!(
                (l.table().q(&stuck, a) + 1.0).abs() < 1e-6,
                "{:?}",
                l.table()
            );
        }
    }

    #[test]
    fn a_seed_repeats_a_run_bit_for_bit() {
        let config = LearnConfig {
            algorithm: Algorithm::Sarsa,
            ..LearnConfig::default()
        };
        let (a, la) = corridor(config, 42, 30);
        let (b, lb) = corridor(config, 42, 30);
        assert_eq!(la, lb);
        assert_eq!(a.table(), b.table());
        let (_, lc) = corridor(config, 43, 30);
        assert_ne!(la, lc);
    }

    /// No exploration: every choice is greedy.
    const GREEDY: Epsilon = Epsilon {
        start: 0.0,
        end: 0.0,
        episodes: 0,
    };

    #[test]
    fn truncation_bootstraps_and_termination_does_not() {
        let config = LearnConfig {
            alpha: 1.0,
            gamma: 0.5,
            epsilon: GREEDY,
            ..LearnConfig::default()
        };
        let mut l = Learner::new(1, config, 0).unwrap();
        let (s, t) = (state("0"), state("1"));
        // Teach Q(t) = 1 first.
        l.begin(&t, &[]).unwrap();
        l.observe(1.0, &state("-"), End::Terminated, &[]).unwrap();
        l.begin(&s, &[]).unwrap();
        l.observe(0.0, &t, End::Truncated, &[]).unwrap();
        assert_eq!(l.table().q(&s, 0), 0.5, "truncated: 0 + 0.5 * Q(t)");
        l.begin(&s, &[]).unwrap();
        l.observe(0.0, &t, End::Terminated, &[]).unwrap();
        assert_eq!(l.table().q(&s, 0), 0.0, "terminated: nothing beyond");
        assert_eq!(l.episodes(), 3);
        let outcomes = l.table().outcomes(&s, 0);
        assert_eq!(outcomes, vec![(t.clone(), 1.0)]);
    }

    #[test]
    fn bad_parameters_and_actions_are_refused() {
        let bad = |c: LearnConfig| Learner::new(2, c, 0).unwrap_err().to_string();
        let d = LearnConfig::default();
        assert!(bad(LearnConfig { alpha: 0.0, ..d }).contains("alpha must be in (0, 1]"));
        assert!(bad(LearnConfig { gamma: 1.5, ..d }).contains("gamma"));
        assert!(
            bad(LearnConfig {
                lambda: f64::NAN,
                ..d
            })
            .contains("lambda")
        );
        assert!(bad(LearnConfig { bonus: -0.5, ..d }).contains("bonus"));
        assert_eq!(
            bad(LearnConfig {
                share_dead_ends: true,
                ..d
            }),
            "sharing dead ends applies only to the model learner (algorithm \"model\")"
        );
        assert!(Learner::new(0, d, 0).is_err());
        let mut l = Learner::new(2, d, 0).unwrap();
        assert!(
            l.begin(&state("0"), &[5])
                .unwrap_err()
                .to_string()
                .contains("outside")
        );
    }

    #[test]
    fn epsilon_falls_on_its_schedule() {
        let e = Epsilon {
            start: 0.5,
            end: 0.1,
            episodes: 4,
        };
        assert_eq!(e.at(0), 0.5);
        assert!((e.at(2) - 0.3).abs() < 1e-12);
        assert_eq!(e.at(4), 0.1);
        assert_eq!(e.at(100), 0.1);
    }

    #[test]
    fn averaging_makes_the_first_estimates_sample_averages() {
        let config = LearnConfig {
            alpha: 0.1,
            averaging: true,
            epsilon: GREEDY,
            ..LearnConfig::default()
        };
        let mut l = Learner::new(1, config, 0).unwrap();
        let (s, goal) = (state("0"), state("1"));
        for (reward, mean) in [(1.0, 1.0), (0.0, 0.5), (0.5, 0.5)] {
            l.begin(&s, &[]).unwrap();
            l.observe(reward, &goal, End::Terminated, &[]).unwrap();
            assert!((l.table().q(&s, 0) - mean).abs() < 1e-12, "{:?}", l.table());
        }
        // Beyond 1/alpha visits the step is alpha.
        for _ in 0..20 {
            l.begin(&s, &[]).unwrap();
            l.observe(0.0, &goal, End::Terminated, &[]).unwrap();
        }
        let before = l.table().q(&s, 0);
        l.begin(&s, &[]).unwrap();
        l.observe(1.0, &goal, End::Terminated, &[]).unwrap();
        assert!((l.table().q(&s, 0) - (before + 0.1 * (1.0 - before))).abs() < 1e-12);
    }
}
