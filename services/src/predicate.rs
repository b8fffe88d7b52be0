//! Controller state: predicates `p in {X, -, 0, 1}` from the dynamics `(phi, phidot)`.
//!
//! `phidot` is estimated from successive values of `phi` by a backward difference smoothed with a
//! first-order low-pass filter (time constant `tau`): a single noisy or clamped step does not flip
//! the predicate. A running controller whose stimulus is present becomes quiescent (`1`) when
//! `|phidot| < epsilon` after at least `warmup` samples, and is active (`0`) otherwise.
//!
//! **Hysteresis.** Once quiescent, a controller stays quiescent until `|phidot|` exceeds
//! `release * epsilon`: sensor noise alone makes a converged controller's `phidot` cross
//! `epsilon` again and again (a Dexter reach under the simulator's default camera noise shows
//! `|phidot|` of 2e-5 at the median and at most 3.5e-4 once converged, so without hysteresis it
//! flips between `0` and `1` hundreds of times a minute). `release = 50` (5e-4 with the default
//! `epsilon`) sits above that noise and below the rate of a target that really moves (a
//! centimetre away at a few centimetres per second gives `|phidot|` of 1e-3 and more). A lost
//! stimulus or a restart forgets the history, so a controller must converge again.
//!
//! **Stalls.** Noise in a large potential hides a stop: a reach toward a ball beyond the arm's
//! span ends with the arm stretched and `phi` near 5e-3, but the ball's triangulated position
//! jitters by millimetres, so `phi` jitters by 3e-4 and `|phidot|` stays near 5e-3 — far above
//! `epsilon`, though the controller makes no progress at all. So a controller is also quiescent
//! when it has **stalled**: for `window` seconds, its rate filtered over `window` (time constant)
//! has stayed within `stall` standard deviations of that filtered rate's own noise, estimated
//! from the spread of the raw rate about it. A controller converging without noise never stalls
//! (the raw rate then stays near the filtered one, so the noise estimate is a small fraction of
//! the rate), and one whose target moves is active again as soon as its filtered rate leaves
//! the band. `stall = 0` turns the test off. At a slow cycle the window widens to
//! [`STALL_SAMPLES`] samples: fewer cannot tell noise from a trend.
//!
//! Defaults, and why: `epsilon = 1e-5` potential units per second resolves the last millimetre of
//! a Cartesian reach (`phi = |e|^2 / 2` is 5e-7 m^2 at 1 mm, and a reach converging at a rate of a
//! few per second moves `phi` by 1e-6 per second there), while a controller pinned at a constrained
//! minimum (an inferior objective in a superior's nullspace) also settles below it — quiescence is
//! "lack of progress", not "phi = 0", as in the paper. `tau = 0.05 s` spans a few control cycles at
//! 100 Hz; `warmup = 3` samples keeps a just-started controller from reading as converged before
//! the filter holds a real derivative. `window = 0.25 s` and `stall = 3`: the out-of-reach reach
//! above reads quiescent about a second after the arm stops (its filtered rate settles within
//! 1e-3 of zero, against a band of 4e-3), while a stall must outlast a quarter second, so a
//! filtered rate that only passes through zero (a turn) is not one.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// The status of one controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Predicate {
    /// "Don't know": the controller is not running.
    #[serde(rename = "X")]
    Unknown,
    /// The target stimulus is absent from the feedback (or the feedback is lost).
    #[serde(rename = "-")]
    Absent,
    /// Active and unconverged.
    #[serde(rename = "0")]
    Active,
    /// Quiescent: `|phidot| < epsilon`.
    #[serde(rename = "1")]
    Converged,
}

impl Predicate {
    pub fn symbol(self) -> char {
        match self {
            Self::Unknown => 'X',
            Self::Absent => '-',
            Self::Active => '0',
            Self::Converged => '1',
        }
    }

    pub fn from_symbol(c: char) -> Option<Self> {
        Some(match c {
            'X' => Self::Unknown,
            '-' => Self::Absent,
            '0' => Self::Active,
            '1' => Self::Converged,
            _ => return None,
        })
    }
}

impl fmt::Display for Predicate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.symbol())
    }
}

/// The discrete state: one predicate per controller, shown as e.g. `X10-`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub struct State(pub Vec<Predicate>);

impl State {
    /// The most superior controller's predicate (the first), if there is one.
    pub fn first(&self) -> Option<Predicate> {
        self.0.first().copied()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl fmt::Display for State {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.iter().try_for_each(|p| write!(f, "{p}"))
    }
}

/// Why a state or a state pattern did not parse.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum StateError {
    #[error("`{0}` is not a predicate (X, -, 0 or 1)")]
    NotPredicate(char),
    #[error("`{0}` is not a predicate (X, -, 0 or 1) nor `*`")]
    NotPattern(char),
}

impl FromStr for State {
    type Err = StateError;
    fn from_str(s: &str) -> Result<Self, StateError> {
        s.chars()
            .map(|c| Predicate::from_symbol(c).ok_or(StateError::NotPredicate(c)))
            .collect::<Result<_, _>>()
            .map(State)
    }
}

impl From<State> for String {
    fn from(s: State) -> String {
        s.to_string()
    }
}

impl TryFrom<String> for State {
    type Error = StateError;
    fn try_from(s: String) -> Result<Self, StateError> {
        s.parse()
    }
}

/// A set of states written like one: a symbol per predicate, `*` for any (`**1` is every
/// three-predicate state whose third controller is quiescent). Goals are stated this way.
///
/// **Invariant**: each position is a predicate or `*`; matching a state allocates nothing.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub struct StatePattern(Vec<Option<Predicate>>);

impl StatePattern {
    /// The number of predicates the pattern is over.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Whether `state` has the pattern's length and each predicate matches.
    pub fn matches(&self, state: &State) -> bool {
        self.0.len() == state.0.len()
            && self
                .0
                .iter()
                .zip(&state.0)
                .all(|(p, q)| p.is_none_or(|p| p == *q))
    }
}

impl fmt::Display for StatePattern {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.iter().try_for_each(|p| match p {
            Some(p) => write!(f, "{p}"),
            None => f.write_str("*"),
        })
    }
}

impl FromStr for StatePattern {
    type Err = StateError;
    fn from_str(s: &str) -> Result<Self, StateError> {
        s.chars()
            .map(|c| match c {
                '*' => Ok(None),
                c => Predicate::from_symbol(c)
                    .map(Some)
                    .ok_or(StateError::NotPattern(c)),
            })
            .collect::<Result<_, _>>()
            .map(StatePattern)
    }
}

impl From<StatePattern> for String {
    fn from(p: StatePattern) -> String {
        p.to_string()
    }
}

impl TryFrom<String> for StatePattern {
    type Error = StateError;
    fn try_from(s: String) -> Result<Self, StateError> {
        s.parse()
    }
}

/// Thresholds of the quiescence test (see the module documentation for the defaults).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PredicateConfig {
    /// Quiescence threshold on `|phidot|`, potential units per second.
    pub epsilon: f64,
    /// Time constant of the `phidot` low-pass filter, seconds.
    pub tau: f64,
    /// Samples before a controller may read as quiescent.
    pub warmup: u32,
    /// A quiescent controller becomes active again only when `|phidot|` exceeds
    /// `release * epsilon` (values below 1 count as 1: no hysteresis).
    pub release: f64,
    /// A stall: the rate filtered over `window` within this many of its noise's standard
    /// deviations for `window` seconds (0: no stall test).
    pub stall: f64,
    /// The stall test's time constant and duration, seconds.
    pub window: f64,
}

impl Default for PredicateConfig {
    fn default() -> Self {
        Self {
            epsilon: 1e-5,
            tau: 0.05,
            warmup: 3,
            release: 50.0,
            stall: 3.0,
            window: 0.25,
        }
    }
}

/// Filtered `phidot` of one controller.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PhiDot {
    last: Option<f64>,
    rate: f64,
    samples: u32,
    /// Quiescent at the last sample (the hysteresis's memory).
    quiescent: bool,
    /// The raw rate filtered over the stall window.
    slow: f64,
    /// The filtered mean square of the raw rate about `slow`.
    spread: f64,
    /// Seconds the stall test has held without a break...
    stalled: f64,
    /// ...and samples.
    still: u32,
}

/// The fewest samples a stall is judged on: the window over which the noise is estimated, and
/// the stall's duration, are at least this many samples, however slow the cycle.
pub const STALL_SAMPLES: u32 = 16;

impl PhiDot {
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes a new `phi` after `dt` seconds; returns the filtered `phidot`. A non-positive or
    /// non-finite `dt`, or a non-finite `phi`, leaves the estimate unchanged.
    pub fn update(&mut self, phi: f64, dt: f64, config: &PredicateConfig) -> f64 {
        if !(dt > 0.0 && dt.is_finite() && phi.is_finite()) {
            return self.rate;
        }
        if let Some(last) = self.last {
            let raw = (phi - last) / dt;
            let alpha = dt / (config.tau.max(0.0) + dt);
            // At a slow cycle the window holds too few samples to tell noise: it widens to
            // STALL_SAMPLES.
            let beta = (dt / (config.window.max(0.0) + dt)).min(1.0 / STALL_SAMPLES as f64);
            if self.samples <= 1 {
                self.rate = raw;
                self.slow = raw;
            } else {
                self.rate += alpha * (raw - self.rate);
                let deviation = raw - self.slow;
                self.slow += beta * deviation;
                self.spread += beta * (deviation * deviation - self.spread);
                // White noise of deviation s in phi gives the raw rate a spread of 2 (s/dt)^2
                // and the slow rate a deviation of about beta * s / dt.
                let noise = beta * (self.spread / 2.0).sqrt();
                let still = config.stall > 0.0 && self.slow.abs() <= config.stall * noise;
                self.stalled = if still { self.stalled + dt } else { 0.0 };
                self.still = if still {
                    self.still.saturating_add(1)
                } else {
                    0
                };
            }
        }
        self.last = Some(phi);
        self.samples = self.samples.saturating_add(1);
        let threshold = if self.quiescent {
            config.epsilon * config.release.max(1.0)
        } else {
            config.epsilon
        };
        let stalled =
            config.stall > 0.0 && self.stalled >= config.window && self.still >= STALL_SAMPLES;
        self.quiescent =
            self.samples >= config.warmup.max(2) && (self.rate.abs() < threshold || stalled);
        self.rate
    }

    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// Forgets the history (the stimulus was lost, or the controller restarted).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// The predicate of a running controller whose stimulus is present (see the module
    /// documentation for the hysteresis); as of the last [`update`](Self::update).
    pub fn predicate(&self) -> Predicate {
        if self.quiescent {
            Predicate::Converged
        } else {
            Predicate::Active
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exponential_convergence_becomes_quiescent() {
        let config = PredicateConfig::default();
        let mut d = PhiDot::new();
        let mut phi = 1.0;
        let mut seen = Vec::new();
        for _ in 0..400 {
            d.update(phi, 0.01, &config);
            seen.push(d.predicate());
            phi *= 0.95;
        }
        assert_eq!(
            seen[0],
            Predicate::Active,
            "a fresh controller is not converged"
        );
        assert_eq!(*seen.last().unwrap(), Predicate::Converged);
        // Once converged on a monotone decay, it stays converged.
        let first = seen
            .iter()
            .position(|p| *p == Predicate::Converged)
            .unwrap();
        assert!(seen[first..].iter().all(|p| *p == Predicate::Converged));
    }

    #[test]
    fn a_constant_potential_is_quiescent_after_warmup() {
        let config = PredicateConfig::default();
        let mut d = PhiDot::new();
        let states: Vec<_> = (0..4)
            .map(|_| {
                d.update(2.0, 0.01, &config);
                d.predicate()
            })
            .collect();
        assert_eq!(
            states,
            [
                Predicate::Active,
                Predicate::Active,
                Predicate::Converged,
                Predicate::Converged
            ]
        );
    }

    /// Issue 12: once quiescent, noise below `release * epsilon` does not make a controller
    /// active again; a real change does; without hysteresis the same noise chatters.
    #[test]
    fn quiescence_has_hysteresis_against_noise() {
        let config = PredicateConfig::default();
        let noisy = |config: &PredicateConfig| {
            let mut d = PhiDot::new();
            for _ in 0..50 {
                d.update(1e-5, 0.01, config);
            }
            assert_eq!(
                d.predicate(),
                Predicate::Converged,
                "a constant phi is quiescent"
            );
            // Seeded noise of up to 1e-6 in phi every 10 ms: the filtered |phidot| wanders
            // around epsilon, up to a few times it, as a converged reach's does.
            let mut flips = 0;
            let mut last = d.predicate();
            let mut x: u64 = 0xCB;
            for _ in 0..1000 {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let jitter = ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2e-6;
                d.update(1e-5 + jitter, 0.01, config);
                if d.predicate() != last {
                    flips += 1;
                    last = d.predicate();
                }
            }
            (flips, d)
        };
        let (flips, mut d) = noisy(&config);
        assert_eq!(flips, 0, "noise under release * epsilon keeps it quiescent");
        // The target moves: phi rises at 1e-2 per second.
        let mut phi = 1e-5;
        for _ in 0..20 {
            phi += 1e-4;
            d.update(phi, 0.01, &config);
        }
        assert_eq!(
            d.predicate(),
            Predicate::Active,
            "a real change is activity"
        );
        let (flips, _) = noisy(&PredicateConfig {
            release: 1.0,
            ..config
        });
        assert!(
            flips > 10,
            "without hysteresis the same noise chatters ({flips} flips)"
        );
    }

    /// Seeded uniform noise in [-1, 1).
    fn noise(x: &mut u64) -> f64 {
        *x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0
    }

    /// A reach stopped short of a target out of range: `phi` flat at 5e-3 under noise of 5e-4,
    /// so `|phidot|` stays far above `epsilon` but where its filtered value crosses zero. It
    /// stalls, and reads quiescent within a second and from then on; without the stall test it
    /// reads quiescent only at the odd crossing. Once the target moves away it is active again.
    #[test]
    fn a_stalled_controller_is_quiescent_under_noise() {
        let config = PredicateConfig::default();
        // The first sample read quiescent, and the share of the last 250 that did.
        let run = |config: &PredicateConfig| {
            let mut d = PhiDot::new();
            let mut x = 7u64;
            let (mut first, mut late) = (None, 0);
            for k in 0..400 {
                d.update(5e-3 + 5e-4 * noise(&mut x), 0.01, config);
                let q = d.predicate() == Predicate::Converged;
                if q && first.is_none() {
                    first = Some(k);
                }
                late += usize::from(q && k >= 150);
            }
            (first, late as f64 / 250.0, d)
        };
        let (first, late, mut d) = run(&config);
        let first = first.expect("the stalled controller reads quiescent");
        assert!(first <= 100, "quiescent after {first} samples");
        assert!(late > 0.95, "quiescent in {late} of the late samples");
        let (_, chatter, _) = run(&PredicateConfig {
            stall: 0.0,
            ..config
        });
        assert!(chatter < 0.2, "without the stall test: {chatter}");
        // The target moves away at 2e-2 per second, well inside the noise per sample.
        let mut x = 9u64;
        let mut phi = 5e-3;
        for _ in 0..50 {
            phi += 2e-4;
            d.update(phi + 5e-4 * noise(&mut x), 0.01, &config);
        }
        assert_eq!(
            d.predicate(),
            Predicate::Active,
            "a moving target is activity"
        );
    }

    /// Progress without noise never reads as a stall, however slow: a decay at a rate of 0.5
    /// per second stays active until the rate test says otherwise.
    #[test]
    fn progress_without_noise_is_not_a_stall() {
        let config = PredicateConfig::default();
        let plain = PredicateConfig {
            stall: 0.0,
            ..config
        };
        let (mut d, mut e) = (PhiDot::new(), PhiDot::new());
        let mut phi = 1.0;
        for _ in 0..3000 {
            d.update(phi, 0.01, &config);
            e.update(phi, 0.01, &plain);
            assert_eq!(d.predicate(), e.predicate(), "phi {phi}");
            phi *= 1.0 - 0.005;
        }
    }

    #[test]
    fn bad_samples_are_ignored() {
        let config = PredicateConfig::default();
        let mut d = PhiDot::new();
        d.update(1.0, 0.01, &config);
        d.update(0.5, 0.01, &config);
        let rate = d.rate();
        assert_eq!(d.update(f64::NAN, 0.01, &config), rate);
        assert_eq!(d.update(0.1, 0.0, &config), rate);
        assert_eq!(d.update(0.1, f64::INFINITY, &config), rate);
    }

    #[test]
    fn state_round_trips_through_its_text() {
        let s: State = "X10-".to_string().try_into().unwrap();
        assert_eq!(
            s.0,
            vec![
                Predicate::Unknown,
                Predicate::Converged,
                Predicate::Active,
                Predicate::Absent
            ]
        );
        assert_eq!(serde_json::to_string(&s).unwrap(), "\"X10-\"");
        assert!(State::try_from("X2".to_string()).is_err());
        assert_eq!("X10-".parse::<State>().unwrap(), s);
        assert_eq!("X*".parse::<State>(), Err(StateError::NotPredicate('*')));
    }

    #[test]
    fn patterns_match_states_of_their_length_with_wildcards() {
        let p: StatePattern = "*1".parse().unwrap();
        let state = |t: &str| t.parse::<State>().unwrap();
        assert!(p.matches(&state("-1")));
        assert!(p.matches(&state("11")));
        assert!(!p.matches(&state("10")));
        assert!(!p.matches(&state("1")), "a shorter state does not match");
        assert!(!p.matches(&state("X11")), "nor a longer one");
        assert_eq!(p.to_string(), "*1");
        assert_eq!(serde_json::to_string(&p).unwrap(), "\"*1\"");
        let five: StatePattern = serde_json::from_str("\"X-01*\"").unwrap();
        assert!(five.matches(&state("X-011")) && !five.matches(&state("X-01")));
        assert!(serde_json::from_str::<StatePattern>("\"1?\"").is_err());
        assert_eq!(
            "1?".parse::<StatePattern>(),
            Err(StateError::NotPattern('?'))
        );
        assert!(
            "".parse::<StatePattern>()
                .unwrap()
                .matches(&State::default())
        );
    }
}
