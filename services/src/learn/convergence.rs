//! A schema's own predicate, from the convergence of its value (the paper, III.D: "maxima in
//! the value function such that |dΦ/dt| < ε capture convergence events in the policy, just as
//! |dφ/dt| < ε captures convergence events in primitive controllers").
//!
//! A schema's value in a state is `Φ(s) = max_a Q(s, a)`. Its goal states are its attractors:
//! nothing follows them, and they rank above every other state. A state is a **maximum** of the
//! value when, for every action taken there, the probability of moving to a state of higher
//! value (a goal, or `Φ(s') > Φ(s) + ε`) is at most a small threshold, by the table's transition
//! counts: the policy can make no progress from it. That gives the schema's predicate the way
//! quiescence gives a controller's:
//! - `1` at a goal, or at any other maximum (the program has converged there, whether or not to
//!   its reward: higher levels see only this bit, as the paper says);
//! - `0` where some action is likely to climb (the program is active, unconverged);
//! - `-` in a state the schema has never seen (nothing it learned applies: its stimulus is
//!   absent).
//!
//! `X` (not run) is the caller's to give: it is about the episode, not the table.

use serde::{Deserialize, Serialize};

use super::Table;
use crate::predicate::{Predicate, State};

/// The thresholds of [`predicate`]: the paper's ε, and how unlikely progress must be.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Convergence {
    /// A next state's value counts as higher when it exceeds this one's by more than
    /// `epsilon` times the table's largest absolute value (so the test does not depend on the
    /// reward's scale).
    pub epsilon: f64,
    /// A state is a maximum when no action moves to a higher value with a probability above
    /// this.
    pub probability: f64,
}

impl Convergence {
    pub const DEFAULT: Self = Self {
        epsilon: 1e-3,
        probability: 0.1,
    };

    pub fn is_default(&self) -> bool {
        *self == Self::DEFAULT
    }

    /// Whether both thresholds are finite and in range (`epsilon ≥ 0`, `probability` in
    /// `[0, 1)`).
    pub fn check(&self) -> Result<(), String> {
        if !(self.epsilon.is_finite() && self.epsilon >= 0.0) {
            return Err(format!(
                "convergence epsilon {} is not a finite value ≥ 0",
                self.epsilon
            ));
        }
        if !(0.0..1.0).contains(&self.probability) {
            return Err(format!(
                "convergence probability {} is not in [0, 1)",
                self.probability
            ));
        }
        Ok(())
    }
}

impl Default for Convergence {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl Table {
    /// `Φ(s) = max_a Q(s, a)`, if the table has values for `s`.
    pub fn value(&self, s: &State) -> Option<f64> {
        self.values
            .get(s)
            .map(|q| q.iter().copied().fold(f64::NEG_INFINITY, f64::max))
    }

    /// The largest absolute action value in the table (1 when it is empty or all zero).
    fn scale(&self) -> f64 {
        let m = self
            .values
            .values()
            .flatten()
            .fold(0.0_f64, |m, q| m.max(q.abs()));
        if m > 0.0 && m.is_finite() { m } else { 1.0 }
    }
}

/// The predicate of a schema with value table `table` and goals `is_goal`, in state `s` (see
/// the module documentation).
pub fn predicate(
    table: &Table,
    is_goal: impl Fn(&State) -> bool,
    s: &State,
    thresholds: Convergence,
) -> Predicate {
    if is_goal(s) {
        return Predicate::Converged;
    }
    let (Some(here), Some(actions)) = (table.value(s), table.transitions.get(s)) else {
        return Predicate::Absent;
    };
    let above = here + thresholds.epsilon * table.scale();
    let climbs = |next: &State| is_goal(next) || table.value(next).is_some_and(|v| v > above);
    let progress = actions.values().any(|outcomes| {
        let total: u64 = outcomes.values().sum();
        let up: u64 = outcomes
            .iter()
            .filter(|(next, _)| climbs(next))
            .map(|(_, n)| n)
            .sum();
        total > 0 && up as f64 > thresholds.probability * total as f64
    });
    if progress {
        Predicate::Active
    } else {
        Predicate::Converged
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(s: &str) -> State {
        State::try_from(s.to_string()).unwrap()
    }

    /// `0-` leads to `00`, which leads to the goal `01`; `1-` only ever comes back to itself
    /// or falls to `-0`, valued lower.
    fn table() -> Table {
        let mut t = Table::new(2);
        for (s, q) in [
            ("0-", [0.5, 0.2]),
            ("00", [0.9, 0.1]),
            ("1-", [0.3, 0.3]),
            ("-0", [0.1, 0.0]),
        ] {
            t.values.insert(state(s), q.to_vec());
        }
        t.count(&state("0-"), 0, &state("00"));
        t.count(&state("0-"), 0, &state("0-"));
        t.count(&state("00"), 0, &state("01"));
        t.count(&state("1-"), 0, &state("1-"));
        t.count(&state("1-"), 1, &state("-0"));
        t
    }

    fn goal(s: &State) -> bool {
        s.0[1] == Predicate::Converged
    }

    fn p(t: &Table, s: &str) -> Predicate {
        predicate(t, goal, &state(s), Convergence::DEFAULT)
    }

    #[test]
    fn a_goal_is_converged_a_climb_active_a_maximum_converged_the_unseen_absent() {
        let t = table();
        assert_eq!(p(&t, "01"), Predicate::Converged, "a goal");
        assert_eq!(p(&t, "0-"), Predicate::Active, "half its moves climb to 00");
        assert_eq!(p(&t, "00"), Predicate::Active, "it moves to the goal");
        assert_eq!(
            p(&t, "1-"),
            Predicate::Converged,
            "nothing from 1- reaches a higher value: a maximum that is not a goal"
        );
        assert_eq!(p(&t, "--"), Predicate::Absent, "never seen");
    }

    #[test]
    fn progress_rarer_than_the_threshold_is_no_progress() {
        let mut t = table();
        // From 1-, one move in twenty climbs to 00.
        for _ in 0..19 {
            t.count(&state("1-"), 1, &state("1-"));
        }
        t.count(&state("1-"), 1, &state("00"));
        assert_eq!(p(&t, "1-"), Predicate::Converged, "1 in 21 is below 0.1");
        let strict = Convergence {
            probability: 0.0,
            ..Convergence::DEFAULT
        };
        assert_eq!(predicate(&t, goal, &state("1-"), strict), Predicate::Active);
    }

    #[test]
    fn a_value_no_higher_than_epsilon_is_not_a_climb() {
        let mut t = Table::new(2);
        // 1- moves only to -0, valued 0.3004: within ε (1e-3 of the scale 0.9) of its 0.3.
        t.values.insert(state("00"), vec![0.9, 0.0]);
        t.values.insert(state("1-"), vec![0.3, 0.3]);
        t.values.insert(state("-0"), vec![0.3004, 0.0]);
        t.count(&state("1-"), 0, &state("-0"));
        assert_eq!(p(&t, "1-"), Predicate::Converged);
        t.values.insert(state("-0"), vec![0.31, 0.0]);
        assert_eq!(p(&t, "1-"), Predicate::Active);
    }

    #[test]
    fn thresholds_out_of_range_are_refused() {
        assert!(Convergence::DEFAULT.check().is_ok());
        for bad in [
            Convergence {
                epsilon: -1.0,
                probability: 0.1,
            },
            Convergence {
                epsilon: f64::NAN,
                probability: 0.1,
            },
            Convergence {
                epsilon: 0.0,
                probability: 1.0,
            },
        ] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
    }
}
