//! The developmental assembler's loop: episodes of control actions in an [`Environment`],
//! rewarded on goal states, learned by a [`Learner`], and evaluated greedily.
//!
//! An environment turns an action index into control: it runs that action (a law, a
//! composition, a stored schema) until the state — the predicates of the controllers the task
//! watches — changes, or until the action's time limit, and reports the state reached. A
//! [`Task`] says which states are goals (reward, episode terminated) and how long an episode may
//! run (truncated). Every episode is drawn from a seed, so a training run repeats bit for bit.
//!
//! The action space is assembled by [`compositions`]: the legal primitives (from
//! `ResourceSet::legal_controllers`) and every subject-to sequence of them up to a depth limit
//! that binds; stored schemas join them as temporally extended actions. A policy whose optimum is
//! not known in advance is judged by [`matches_reference`] against [`model_values`], the optimal
//! values of the model a long run's transition counts define, in its [`decisive_states`].

use cb_services::learn::{End, LearnConfig, LearnError, Learner, Table};
use cb_services::{BoundLaw, ControlLaw, ControllerSpec, ResourceSet, State, StatePattern};
use serde::{Deserialize, Serialize};

/// The assembled action space's laws: every sequence of up to `depth` distinct primitives, most
/// superior first, that binds to `resources` (the paper's "limit" on concurrent actions: 1 runs
/// one controller at a time, 2 adds each subject to one other, ...). Each is named by its
/// primitives' names, `inferior <| superior`.
pub fn compositions(
    primitives: &[(String, ControllerSpec)],
    depth: usize,
    resources: &ResourceSet,
) -> Vec<(String, ControlLaw)> {
    let mut out = Vec::new();
    let mut frontier: Vec<Vec<usize>> = vec![Vec::new()];
    for _ in 0..depth {
        let mut next = Vec::new();
        for seq in &frontier {
            for i in 0..primitives.len() {
                if seq.contains(&i) {
                    continue;
                }
                let mut s = seq.clone();
                s.push(i);
                let law = ControlLaw::prioritized(s.iter().map(|&k| primitives[k].1.clone()));
                if BoundLaw::bind(law.clone(), resources).is_ok() {
                    let name = s
                        .iter()
                        .rev()
                        .map(|&k| primitives[k].0.as_str())
                        .collect::<Vec<_>>()
                        .join(" <| ");
                    out.push((name, law));
                    next.push(s);
                }
            }
        }
        frontier = next;
    }
    out
}

/// Why an episode could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EpisodeError {
    #[error(transparent)]
    Learn(#[from] LearnError),
    /// The environment's own error (binding an action, a robot that failed).
    #[error(transparent)]
    Environment(Box<dyn std::error::Error + Send + Sync>),
}

impl EpisodeError {
    fn environment(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self::Environment(Box::new(e))
    }
}

/// Where episodes happen.
pub trait Environment {
    /// Why an episode could not start or an action could not run.
    type Error: std::error::Error + Send + Sync + 'static;
    /// The number of actions.
    fn actions(&self) -> usize;
    /// Starts a fresh episode drawn from `seed`; returns its first state.
    fn reset(&mut self, seed: u64) -> Result<State, Self::Error>;
    /// Runs `action` until the state changes or the action's time limit; returns the state
    /// reached.
    fn act(&mut self, action: usize) -> Result<State, Self::Error>;
}

/// What an episode is for.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Task {
    /// Goal states; `*` matches any predicate.
    pub goals: Vec<StatePattern>,
    /// Reward on reaching a goal (the episode terminates there).
    pub goal_reward: f64,
    /// Reward of every action (a cost when negative).
    pub step_reward: f64,
    /// Actions per episode before it is truncated.
    pub max_actions: usize,
}

impl Task {
    pub fn is_goal(&self, s: &State) -> bool {
        self.goals.iter().any(|g| g.matches(s))
    }
}

/// How one episode went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    pub actions: usize,
    pub ret: f64,
    pub reached: bool,
    /// The states visited, from the first.
    pub states: Vec<State>,
    /// The actions taken.
    pub taken: Vec<usize>,
}

impl Episode {
    /// An episode that starts in `s`, no action taken yet.
    fn start(s: &State, task: &Task) -> Self {
        Self {
            actions: 0,
            ret: 0.0,
            reached: task.is_goal(s),
            states: vec![s.clone()],
            taken: Vec::new(),
        }
    }
}

/// Runs one learning episode.
pub fn learn_episode<E: Environment + ?Sized>(
    env: &mut E,
    learner: &mut Learner,
    task: &Task,
    seed: u64,
) -> Result<Episode, EpisodeError> {
    let mut s = env.reset(seed).map_err(EpisodeError::environment)?;
    let mut out = Episode::start(&s, task);
    if out.reached {
        return Ok(out);
    }
    let mut a = learner.begin(&s, &[])?;
    loop {
        let next = env.act(a).map_err(EpisodeError::environment)?;
        out.actions += 1;
        out.taken.push(a);
        out.states.push(next.clone());
        let reached = task.is_goal(&next);
        let reward = task.step_reward + if reached { task.goal_reward } else { 0.0 };
        out.ret += reward;
        let end = if reached {
            End::Terminated
        } else if out.actions >= task.max_actions {
            End::Truncated
        } else {
            End::Continue
        };
        s = next;
        match learner.observe(reward, &s, end, &[])? {
            Some(next_action) => a = next_action,
            None => {
                out.reached = reached;
                return Ok(out);
            }
        }
    }
}

/// Runs the greedy policy of `table` for one episode, learning nothing.
pub fn greedy_episode<E: Environment + ?Sized>(
    env: &mut E,
    table: &Table,
    task: &Task,
    seed: u64,
) -> Result<Episode, EpisodeError> {
    let mut s = env.reset(seed).map_err(EpisodeError::environment)?;
    let all: Vec<usize> = (0..table.actions).collect();
    let mut out = Episode::start(&s, task);
    while !out.reached && out.actions < task.max_actions {
        let a = table
            .greedy(&s, &all)
            .expect("the action space is not empty");
        s = env.act(a).map_err(EpisodeError::environment)?;
        out.actions += 1;
        out.taken.push(a);
        out.states.push(s.clone());
        out.reached = task.is_goal(&s);
        out.ret += task.step_reward + if out.reached { task.goal_reward } else { 0.0 };
    }
    Ok(out)
}

/// The optimal action values of the model that `experience`'s transition counts define, by value
/// iteration: each observed action leads to each observed next state with its observed
/// frequency, costs `task.step_reward` and earns `task.goal_reward` on reaching a goal (where the
/// episode ends). An action never tried in a state is worth what never reaching a goal is worth,
/// `step_reward / (1 - gamma)`. The counts of many episodes give far steadier values than a
/// learner's running estimates, so a policy can be judged against them.
pub fn model_values(experience: &Table, task: &Task, gamma: f64) -> Table {
    let floor = task.step_reward / (1.0 - gamma).max(1e-6);
    let mut q = Table::new(experience.actions);
    q.transitions = experience.transitions.clone();
    for s in experience.transitions.keys() {
        q.values.insert(s.clone(), vec![floor; experience.actions]);
    }
    let all: Vec<usize> = (0..experience.actions).collect();
    for _ in 0..1000 {
        let mut change = 0.0f64;
        let before = q.clone();
        for (s, by_action) in &experience.transitions {
            for (&a, next) in by_action {
                let total: u64 = next.values().sum();
                if total == 0 || a >= experience.actions {
                    continue;
                }
                let value: f64 = next
                    .iter()
                    .map(|(n, &c)| {
                        let p = c as f64 / total as f64;
                        let future = if task.is_goal(n) {
                            task.goal_reward
                        } else if before.values.contains_key(n) {
                            gamma * before.max(n, &all)
                        } else {
                            gamma * floor
                        };
                        p * (task.step_reward + future)
                    })
                    .sum();
                let slot = &mut q.values.get_mut(s).expect("inserted above")[a];
                change = change.max((value - *slot).abs());
                *slot = value;
            }
        }
        if change < 1e-12 {
            break;
        }
    }
    q
}

/// The states where a policy's choice matters, by `reference`'s values: those its greedy policy
/// reaches from `starts` (with an observed probability of at least `min_p` at each step), and
/// from which a goal is worth reaching (a positive value: hopeless states, where every action
/// only costs, are left out).
pub fn decisive_states(reference: &Table, starts: &[State], min_p: f64) -> Vec<State> {
    let all: Vec<usize> = (0..reference.actions).collect();
    let mut todo: Vec<State> = starts.to_vec();
    let mut out: Vec<State> = Vec::new();
    while let Some(s) = todo.pop() {
        if out.contains(&s) || !reference.values.contains_key(&s) {
            continue;
        }
        let Some(a) = reference.greedy(&s, &all) else {
            continue;
        };
        for (next, p) in reference.outcomes(&s, a) {
            if p >= min_p {
                todo.push(next);
            }
        }
        out.push(s);
    }
    out.retain(|s| reference.max(s, &all) > 0.0);
    out.sort();
    out
}

/// Whether `table`'s greedy policy is optimal by `reference`'s values (a table learned far
/// longer): in every one of `states`, its greedy action is worth, to the reference, within
/// `tolerance` of the reference's best. Near-ties count as optimal either way.
pub fn matches_reference(
    table: &Table,
    reference: &Table,
    states: &[State],
    tolerance: f64,
) -> bool {
    let all: Vec<usize> = (0..table.actions).collect();
    states.iter().all(|s| {
        table.values.contains_key(s)
            && table
                .greedy(s, &all)
                .is_some_and(|a| reference.q(s, a) >= reference.max(s, &all) - tolerance)
    })
}

/// A training run: after each learning episode, the greedy policy's mean return over the
/// evaluation seeds, and whether it is the optimal policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Curve {
    pub seed: u64,
    /// Greedy evaluation return after each episode.
    pub returns: Vec<f64>,
    /// Fraction of evaluation episodes that reached a goal, after each episode.
    pub success: Vec<f64>,
    /// Whether the greedy policy was optimal after each episode (by the task's own test).
    pub optimal: Vec<bool>,
}

impl Curve {
    /// The first episode (counting from 1) after which the greedy policy was optimal and stayed
    /// so to the end of the run.
    pub fn episodes_to_optimal_policy(&self) -> Option<usize> {
        match self.optimal.iter().rposition(|o| !o) {
            None if !self.optimal.is_empty() => Some(1),
            None => None,
            Some(i) if i + 1 < self.optimal.len() => Some(i + 2),
            Some(_) => None,
        }
    }

    /// The first episode (counting from 1) after which the greedy policy scored `optimal`
    /// (within `tolerance`) and kept it to the end.
    pub fn episodes_to_optimal(&self, optimal: f64, tolerance: f64) -> Option<usize> {
        let ok = |r: &f64| (r - optimal).abs() <= tolerance || *r > optimal;
        let last_bad = self.returns.iter().rposition(|r| !ok(r));
        match last_bad {
            None => Some(1),
            Some(i) if i + 1 < self.returns.len() => Some(i + 2),
            Some(_) => None,
        }
    }
}

/// Learns `episodes` episodes from `seed` (episode `k` is drawn from `seed * 1_000_003 + k`),
/// evaluating the greedy policy on `evaluation` fixed seeds after each and testing it with
/// `optimal`; `progress` is called after each episode.
#[allow(clippy::too_many_arguments)]
pub fn train<E: Environment + ?Sized>(
    env: &mut E,
    config: LearnConfig,
    task: &Task,
    seed: u64,
    episodes: usize,
    evaluation: &[u64],
    optimal: &dyn Fn(&Table) -> bool,
    mut progress: impl FnMut(usize, &Episode),
) -> Result<(Table, Curve), EpisodeError> {
    let mut watch = |w: Watch<'_>| {
        progress(w.episode, w.learned);
        true
    };
    let optimal = |t: &Table| optimal(t);
    train_watched(
        env, config, task, seed, episodes, evaluation, &optimal, &mut watch,
    )
}

/// How [`train_watched`] judges whether each episode's greedy policy is optimal: at once, or
/// (where what it is judged against is still being made, a reference run on another core)
/// once it can, before the last episode is shown.
pub trait Judging {
    /// Whether `table`'s greedy policy is optimal, or `None` if that cannot be told yet.
    fn now(&self, table: &Table) -> Option<bool>;
    /// The same, waiting until it can be told.
    fn at_last(&self, table: &Table) -> bool;
}

impl<F: Fn(&Table) -> bool> Judging for F {
    fn now(&self, table: &Table) -> Option<bool> {
        Some(self(table))
    }
    fn at_last(&self, table: &Table) -> bool {
        self(table)
    }
}

/// What [`train_watched`] shows after each episode.
#[derive(Debug)]
pub struct Watch<'a> {
    /// The episode just learned (from 0).
    pub episode: usize,
    pub learned: &'a Episode,
    /// The learning curve so far, this episode's evaluation included.
    pub curve: &'a Curve,
    /// What has been learned so far.
    pub table: &'a Table,
}

/// [`train`], showing `watch` each episode's outcome, the curve so far and the table; it stops
/// early (with what was learned) when `watch` returns `false`. Episodes `optimal` cannot judge
/// yet read as not optimal in the curve until it can: every one is judged before the last
/// episode is shown (or the run returns).
#[allow(clippy::too_many_arguments)]
pub fn train_watched<E: Environment + ?Sized>(
    env: &mut E,
    config: LearnConfig,
    task: &Task,
    seed: u64,
    episodes: usize,
    evaluation: &[u64],
    optimal: &dyn Judging,
    watch: &mut dyn FnMut(Watch<'_>) -> bool,
) -> Result<(Table, Curve), EpisodeError> {
    let mut learner = Learner::new(env.actions(), config, seed)?;
    let mut curve = Curve {
        seed,
        returns: Vec::with_capacity(episodes),
        success: Vec::with_capacity(episodes),
        optimal: Vec::with_capacity(episodes),
    };
    // Episodes not judged yet, with their tables.
    let mut pending: Vec<(usize, Table)> = Vec::new();
    for k in 0..episodes {
        let episode = learn_episode(
            env,
            &mut learner,
            task,
            seed.wrapping_mul(1_000_003).wrapping_add(k as u64),
        )?;
        let mut total = 0.0;
        let mut reached = 0usize;
        for &e in evaluation {
            let g = greedy_episode(env, learner.table(), task, e)?;
            total += g.ret;
            reached += usize::from(g.reached);
        }
        let n = evaluation.len().max(1) as f64;
        curve.returns.push(total / n);
        curve.success.push(reached as f64 / n);
        match optimal.now(learner.table()) {
            Some(judged) => curve.optimal.push(judged),
            None => {
                pending.push((k, learner.table().clone()));
                curve.optimal.push(false);
            }
        }
        if k + 1 == episodes {
            settle(optimal, &mut pending, &mut curve);
        }
        let go_on = watch(Watch {
            episode: k,
            learned: &episode,
            curve: &curve,
            table: learner.table(),
        });
        if !go_on {
            break;
        }
    }
    settle(optimal, &mut pending, &mut curve);
    Ok((learner.into_table(), curve))
}

/// Judges the episodes whose judgement was put off, waiting until `optimal` can.
fn settle(optimal: &dyn Judging, pending: &mut Vec<(usize, Table)>, curve: &mut Curve) {
    for (k, table) in pending.drain(..) {
        curve.optimal[k] = optimal.at_last(&table);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three states `-`, `0`, `1`: action 0 (search) takes `-` to `0` half the time (by seed),
    /// action 1 (track) takes `0` to `1`; anything else stays.
    struct Toy {
        s: char,
        rng: u64,
    }

    impl Environment for Toy {
        type Error = cb_services::predicate::StateError;
        fn actions(&self) -> usize {
            2
        }
        fn reset(&mut self, seed: u64) -> Result<State, Self::Error> {
            self.rng = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
            self.s = if seed.is_multiple_of(2) { '-' } else { '0' };
            State::try_from(self.s.to_string())
        }
        fn act(&mut self, action: usize) -> Result<State, Self::Error> {
            self.rng = self
                .rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let coin = (self.rng >> 33).is_multiple_of(2);
            self.s = match (self.s, action) {
                ('-', 0) if coin => '0',
                ('0', 1) => '1',
                (s, _) => s,
            };
            State::try_from(self.s.to_string())
        }
    }

    fn task() -> Task {
        Task {
            goals: vec!["1".parse().unwrap()],
            goal_reward: 1.0,
            step_reward: -0.1,
            max_actions: 10,
        }
    }

    #[test]
    fn the_toy_searchtrack_is_learned_and_repeats_for_a_seed() {
        let mut env = Toy { s: '-', rng: 0 };
        let run = |env: &mut Toy| {
            let optimal = |t: &Table| {
                let s = |x: &str| State::try_from(x.to_string()).unwrap();
                t.greedy(&s("-"), &[0, 1]) == Some(0) && t.greedy(&s("0"), &[0, 1]) == Some(1)
            };
            train(
                env,
                LearnConfig::default(),
                &task(),
                5,
                40,
                &[1, 3, 5],
                &optimal,
                |_, _| {},
            )
            .unwrap()
        };
        let (table, curve) = run(&mut env);
        let all = [0, 1];
        assert_eq!(
            table.greedy(&State::try_from("-".to_string()).unwrap(), &all),
            Some(0)
        );
        assert_eq!(
            table.greedy(&State::try_from("0".to_string()).unwrap(), &all),
            Some(1)
        );
        // From `0` the optimum is one action: 1 - 0.1.
        let optimal = 0.9;
        assert!(
            curve.episodes_to_optimal(optimal, 1e-9).is_some(),
            "{:?}",
            curve.returns
        );
        assert!(
            curve.episodes_to_optimal_policy().is_some(),
            "{:?}",
            curve.optimal
        );
        let again = run(&mut env);
        assert_eq!(again.1, curve, "bit for bit");
        assert_eq!(again.0, table);
    }

    #[test]
    fn a_policy_is_judged_on_the_states_the_reference_policy_visits() {
        let mut env = Toy { s: '-', rng: 0 };
        let optimal = |_: &Table| false;
        let (reference, _) = train(
            &mut env,
            LearnConfig::default(),
            &task(),
            1,
            200,
            &[],
            &optimal,
            |_, _| {},
        )
        .unwrap();
        let s = |x: &str| State::try_from(x.to_string()).unwrap();
        assert_eq!(
            decisive_states(&reference, &[s("-")], 0.05),
            [s("-"), s("0")]
        );
        assert!(matches_reference(
            &reference,
            &reference,
            &[s("-"), s("0")],
            0.0
        ));
        let mut wrong = reference.clone();
        wrong.values.insert(s("0"), vec![1.0, 0.0]);
        assert!(!matches_reference(
            &wrong,
            &reference,
            &[s("-"), s("0")],
            0.05
        ));
        let mut unseen = reference.clone();
        unseen.values.remove(&s("-"));
        assert!(!matches_reference(
            &unseen,
            &reference,
            &[s("-"), s("0")],
            0.05
        ));
    }

    #[test]
    fn goals_match_with_wildcards() {
        let t = Task {
            goals: vec!["*1".parse().unwrap()],
            ..task()
        };
        assert!(t.is_goal(&State::try_from("-1".to_string()).unwrap()));
        assert!(!t.is_goal(&State::try_from("10".to_string()).unwrap()));
        assert!(!t.is_goal(&State::try_from("1".to_string()).unwrap()));
    }

    #[test]
    fn episodes_to_optimal_needs_the_optimum_kept() {
        let c = Curve {
            seed: 0,
            returns: vec![0.0, 0.9, 0.5, 0.9, 0.9],
            success: vec![],
            optimal: vec![false, true, false, true, true],
        };
        assert_eq!(c.episodes_to_optimal_policy(), Some(4));
        assert_eq!(c.episodes_to_optimal(0.9, 1e-9), Some(4));
        let never = Curve {
            returns: vec![0.9, 0.0],
            ..c.clone()
        };
        assert_eq!(never.episodes_to_optimal(0.9, 1e-9), None);
    }
}
