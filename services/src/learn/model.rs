//! [`Algorithm::Model`](super::Algorithm::Model): the model the experience defines, and its
//! optimal values.
//!
//! Each action's outcomes in a state are its observed next states at their observed
//! frequencies, with the mean reward of each; nothing follows a terminal state. After every
//! step the values are the model's optimal ones, by value iteration from the values so far.
//!
//! **Dead ends shared** ([`LearnConfig::share_dead_ends`](super::LearnConfig)). A dead end is a
//! state, not terminal, where every action of the space has been taken and each only ever led
//! back to it: nothing done there gets anywhere (REACHGRAB's `11-`, a ball out of reach). When
//! several actions of a state have led to dead ends, how often they do is taken to be a fact of
//! the episode (where the ball lies), not of the action: their chance of a dead end is the
//! one their counts give together, and each keeps its own outcomes otherwise. An action's value
//! is then judged by what it does when it can do anything, not by how many dead ends its own
//! few samples happened to hold. Where the actions differ only in what they do short of a
//! dead end, that difference no longer drowns in the spread of each one's own dead-end count
//! (REACHGRAB's compositions and `reach` differ by 0.11 in value, and a sample of either spreads
//! by about 0.65 with a ball out of reach 28% of the time).
//!
//! The counts are shared only while they agree: when a chi-square test of homogeneity rejects
//! one rate for all the actions in a state at [`SHARING_REFUSED_AT`] (the actions really do
//! differ in how often they strand the robot), each keeps its own counts there. An action
//! whose every outcome so far was a dead end also keeps its own: nothing says what else it does.

use std::collections::{BTreeMap, BTreeSet};

use super::{Learner, State};

/// [`Algorithm::Model`](super::Algorithm::Model)'s value iteration stops when no value moves
/// by more than this...
pub const MODEL_TOLERANCE: f64 = 1e-9;
/// ...or after this many sweeps (each shrinks an error by `gamma`).
pub const MODEL_SWEEPS: usize = 500;

/// The significance level at which dead-end counts stop being shared in a state: the chance
/// that actions with one true rate give counts as uneven as those seen.
pub const SHARING_REFUSED_AT: f64 = 0.01;
/// The standard normal quantile of `1 - SHARING_REFUSED_AT`.
const SHARING_Z: f64 = 2.326_347_874;

/// One action's outcomes in one state, as the model has them.
#[derive(Debug)]
struct Outcomes {
    action: usize,
    /// Times taken.
    n: f64,
    /// Mean reward.
    reward: f64,
    /// Next states and their probabilities.
    next: Vec<(State, f64)>,
}

/// The model: each state's actions' outcomes, in state and action order.
type Model = Vec<(State, Vec<Outcomes>)>;

impl Learner {
    /// The model's optimal values by value iteration (Gauss-Seidel sweeps, in state order, from
    /// the values so far) until no value moves by more than [`MODEL_TOLERANCE`] or
    /// [`MODEL_SWEEPS`] sweeps; the same with the exploration bonus into the values the learner
    /// acts on. An action never taken in a state keeps `initial`.
    pub(super) fn solve_model(&mut self) {
        let model = self.model();
        let mut values = std::mem::take(&mut self.table.values);
        self.sweep_model(&model, &mut values, 0.0);
        self.table.values = values;
        if self.config.bonus > 0.0 {
            let mut optimistic = std::mem::take(&mut self.optimistic);
            self.sweep_model(&model, &mut optimistic, self.config.bonus);
            self.optimistic = optimistic;
        }
    }

    /// The model the counts define (with dead ends shared when the config says so).
    fn model(&self) -> Model {
        let dead = if self.config.share_dead_ends {
            self.dead_ends()
        } else {
            BTreeSet::new()
        };
        self.table
            .transitions
            .iter()
            .map(|(s, by_action)| {
                let mut outcomes: Vec<Outcomes> = by_action
                    .iter()
                    .filter_map(|(&a, next)| {
                        let total: u64 = next.values().sum();
                        if total == 0 || a >= self.table.actions {
                            return None;
                        }
                        let n = total as f64;
                        let reward = self.rewards.get(&(s.clone(), a)).copied().unwrap_or(0.0) / n;
                        let next = next
                            .iter()
                            .map(|(t, &c)| (t.clone(), c as f64 / n))
                            .collect();
                        Some(Outcomes {
                            action: a,
                            n,
                            reward,
                            next,
                        })
                    })
                    .collect();
                if !dead.is_empty() {
                    self.share(s, &dead, &mut outcomes);
                }
                (s.clone(), outcomes)
            })
            .collect()
    }

    /// The model's dead ends (see the module documentation).
    fn dead_ends(&self) -> BTreeSet<State> {
        self.table
            .transitions
            .iter()
            .filter(|(t, by_action)| {
                !self.terminal.contains(*t)
                    && by_action.len() == self.table.actions
                    && by_action.values().all(|next| next.keys().all(|u| u == *t))
            })
            .map(|(t, _)| t.clone())
            .collect()
    }

    /// Shares the dead-end counts of the actions of `s` that have led to one of `dead` (from
    /// another state), unless the counts reject one rate for them all.
    fn share(&self, s: &State, dead: &BTreeSet<State>, outcomes: &mut [Outcomes]) {
        let Some(by_action) = self.table.transitions.get(s) else {
            return;
        };
        // A dead end reached from `s` (not `s` itself, if it is one).
        let strands = |t: &State| t != s && dead.contains(t);
        let dead_count = |a: usize| -> u64 {
            by_action[&a]
                .iter()
                .filter(|(t, _)| strands(t))
                .map(|(_, c)| c)
                .sum()
        };
        // The pool: actions that led to a dead end, with (times taken, times stranded).
        let pool: Vec<(usize, f64, f64)> = outcomes
            .iter()
            .map(|o| (o.action, o.n, dead_count(o.action) as f64))
            .filter(|&(_, _, d)| d > 0.0)
            .collect();
        if pool.len() < 2 {
            return;
        }
        let taken: f64 = pool.iter().map(|p| p.1).sum();
        let stranded: f64 = pool.iter().map(|p| p.2).sum();
        let rate = stranded / taken;
        if rate >= 1.0 {
            return;
        }
        let chi2: f64 = pool
            .iter()
            .map(|&(_, n, d)| (d - n * rate).powi(2) / (n * rate * (1.0 - rate)))
            .sum();
        if chi2 > chi2_critical(pool.len() - 1) {
            return;
        }
        // Where the pool's dead ends lead, and their mean rewards, over the pool.
        let mut into: BTreeMap<&State, (f64, f64)> = BTreeMap::new();
        for &(a, _, _) in &pool {
            for (t, &c) in &by_action[&a] {
                if strands(t) {
                    let e = into.entry(t).or_default();
                    e.0 += c as f64;
                    e.1 += self.outcome_reward(s, a, t);
                }
            }
        }
        for o in outcomes.iter_mut() {
            let Some(&(_, n, d)) = pool.iter().find(|p| p.0 == o.action) else {
                continue;
            };
            if d >= n {
                continue;
            }
            let own = &by_action[&o.action];
            let mut next = Vec::with_capacity(own.len());
            let mut reward = 0.0;
            for (t, &c) in own.iter().filter(|(t, _)| !strands(t)) {
                let p = (1.0 - rate) * c as f64 / (n - d);
                reward += p * self.outcome_reward(s, o.action, t) / c as f64;
                next.push((t.clone(), p));
            }
            for (t, &(c, r)) in &into {
                let p = rate * c / stranded;
                reward += p * r / c;
                next.push(((*t).clone(), p));
            }
            o.reward = reward;
            o.next = next;
        }
    }

    /// The sum of the rewards of the steps that took `a` in `s` to `t`.
    fn outcome_reward(&self, s: &State, a: usize, t: &State) -> f64 {
        self.outcome_rewards
            .get(&(s.clone(), a))
            .and_then(|by_next| by_next.get(t))
            .copied()
            .unwrap_or(0.0)
    }

    /// Value iteration on `model` into `values`, each action's value raised by
    /// `bonus / sqrt(visits)`.
    fn sweep_model(&self, model: &Model, values: &mut BTreeMap<State, Vec<f64>>, bonus: f64) {
        let gamma = self.config.gamma;
        let (actions, initial) = (self.table.actions, self.table.initial);
        let value_of = |values: &BTreeMap<State, Vec<f64>>, t: &State| {
            values.get(t).map_or(initial, |q| {
                q.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            })
        };
        for _ in 0..MODEL_SWEEPS {
            let mut change = 0.0f64;
            for (s, outcomes) in model {
                for o in outcomes {
                    let future: f64 = o
                        .next
                        .iter()
                        .map(|(t, p)| {
                            let v = if self.terminal.contains(t) {
                                0.0
                            } else {
                                value_of(values, t)
                            };
                            p * v
                        })
                        .sum();
                    let q = o.reward + bonus / o.n.sqrt() + gamma * future;
                    let slot = &mut values
                        .entry(s.clone())
                        .or_insert_with(|| vec![initial; actions])[o.action];
                    change = change.max((q - *slot).abs());
                    *slot = q;
                }
            }
            if change <= MODEL_TOLERANCE {
                break;
            }
        }
    }
}

/// The `1 - SHARING_REFUSED_AT` quantile of the chi-square distribution with `df` degrees of
/// freedom (Wilson and Hilferty's cube-root approximation: within 2% from one degree up).
fn chi2_critical(df: usize) -> f64 {
    let k = df as f64;
    let h = 2.0 / (9.0 * k);
    k * (1.0 - h + SHARING_Z * h.sqrt()).powi(3)
}

#[cfg(test)]
mod tests {
    use super::super::{Algorithm, End, Epsilon, LearnConfig};
    use super::*;

    fn state(s: &str) -> State {
        State::try_from(s.to_string()).unwrap()
    }

    fn learner(share: bool) -> Learner {
        let config = LearnConfig {
            algorithm: Algorithm::Model,
            share_dead_ends: share,
            epsilon: Epsilon {
                start: 0.0,
                end: 0.0,
                episodes: 0,
            },
            ..LearnConfig::default()
        };
        Learner::new(3, config, 0).unwrap()
    }

    /// One episode from `start`: each step the action taken (the only one allowed), its reward,
    /// the state reached and how the step ended.
    fn episode(l: &mut Learner, start: &State, steps: &[(usize, f64, &State, End)]) {
        l.begin(start, &[steps[0].0]).unwrap();
        for (i, &(_, reward, next, end)) in steps.iter().enumerate() {
            let allowed: &[usize] = match steps.get(i + 1) {
                Some(step) => std::slice::from_ref(&step.0),
                None => &[],
            };
            l.observe(reward, next, end, allowed).unwrap();
        }
    }

    /// In `s`, `stranded[a]` times action `a` led to the dead end `d` (where every action
    /// loops back, at a cost of 0.1 a step), and `reached[a]` times to the goal (reward 1).
    fn experience(share: bool, stranded: [u32; 2], reached: [u32; 2]) -> Learner {
        let (s, d, goal) = (state("1X-"), state("11-"), state("111"));
        let mut l = learner(share);
        // The dead end is found: every action taken there loops back.
        episode(
            &mut l,
            &s,
            &[
                (0, -0.1, &d, End::Continue),
                (0, -0.1, &d, End::Continue),
                (1, -0.1, &d, End::Continue),
                (2, -0.1, &d, End::Truncated),
            ],
        );
        for a in 0..2 {
            let first = usize::from(a == 0);
            for _ in first..stranded[a] as usize {
                episode(&mut l, &s, &[(a, -0.1, &d, End::Truncated)]);
            }
            for _ in 0..reached[a] {
                episode(&mut l, &s, &[(a, 1.0, &goal, End::Terminated)]);
            }
        }
        l
    }

    #[test]
    fn dead_ends_met_by_two_actions_are_shared_while_their_counts_agree() {
        // Three of four outcomes stranded for action 0, one of four for action 1: within
        // chance of one rate, one half.
        let s = state("1X-");
        let shared = experience(true, [3, 1], [1, 3]);
        let own = experience(false, [3, 1], [1, 3]);
        // The dead end is worth 0.1 a step for ever: -1 at gamma 0.9. Either action then
        // strands half the time and reaches the goal otherwise:
        // 0.5 (-0.1 + 0.9 (-1)) + 0.5 (1) = 0.
        for a in 0..2 {
            let q = shared.table().q(&s, a);
            assert!(q.abs() < 1e-6, "action {a}: {q}");
        }
        // Each on its own counts: -0.5 and 0.5.
        assert!((own.table().q(&s, 0) + 0.5).abs() < 1e-6);
        assert!((own.table().q(&s, 1) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn counts_that_reject_one_rate_are_not_shared() {
        // 19 of 20 against 1 of 20: no chance of one rate.
        let s = state("1X-");
        let shared = experience(true, [19, 1], [1, 19]);
        let own = experience(false, [19, 1], [1, 19]);
        for a in 0..2 {
            assert_eq!(shared.table().q(&s, a), own.table().q(&s, a), "action {a}");
        }
    }

    #[test]
    fn an_action_that_only_ever_stranded_keeps_its_own_counts() {
        let s = state("1X-");
        let shared = experience(true, [2, 1], [0, 3]);
        // Action 0 only ever led to the dead end: worth it, -1.
        assert!((shared.table().q(&s, 0) + 1.0).abs() < 1e-6);
        // Action 1 shares the rate 3/6: 0.5 (-1) + 0.5 (1) = 0.
        assert!(shared.table().q(&s, 1).abs() < 1e-6);
    }

    #[test]
    fn without_a_dead_end_nothing_is_shared() {
        // Action 2 is never taken in `11-`, so `11-` is not known to be a dead end.
        let (s, d, goal) = (state("1X-"), state("11-"), state("111"));
        let mut shared = learner(true);
        let mut own = learner(false);
        for l in [&mut shared, &mut own] {
            episode(
                l,
                &s,
                &[(0, -0.1, &d, End::Continue), (1, -0.1, &d, End::Truncated)],
            );
            for _ in 0..3 {
                episode(l, &s, &[(1, -0.1, &d, End::Truncated)]);
                episode(l, &s, &[(0, 1.0, &goal, End::Terminated)]);
            }
        }
        for a in 0..2 {
            assert_eq!(shared.table().q(&s, a), own.table().q(&s, a), "action {a}");
        }
    }

    #[test]
    fn the_critical_values_are_the_tables() {
        // Chi-square at 1%: 6.635 (1 degree), 9.210 (2), 11.345 (3), 23.209 (10).
        for (df, table) in [(1, 6.635), (2, 9.210), (3, 11.345), (10, 23.209)] {
            let c = chi2_critical(df);
            assert!((c - table).abs() / table < 0.02, "{df}: {c} vs {table}");
        }
    }
}
