//! Learning a schema spec on the simulated robot it names: one training run per seed (the first
//! seed's schema kept, with what its searches remember), each run judged after every episode
//! against the policy the spec knows to be optimal, or else against the optimal values of the
//! model a long reference run's transition counts define, in the states where the choice
//! matters. [`evaluate`] runs a stored schema's greedy policy on fresh episodes of the robot it
//! is bound to, without learning, each from the schema as stored, over the cores.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, OnceLock, PoisonError};

use cb_actors::assembler::{
    Curve, EpisodeError, Judging, Task, Watch, decisive_states, greedy_episode, matches_reference,
    model_values, train, train_watched,
};
use cb_actors::contract::Address;
use cb_actors::memory::{MemoryError, Provenance, Schema};
use cb_actors::spec::{Judge, SchemaSpec};
use cb_services::State;
use cb_services::learn::{Algorithm, Epsilon, LearnConfig, Table};

use crate::model::Model;
pub use crate::parallel::workers;
use crate::specs::{self, SimSpec, SpecBindError};
use crate::tasks::{BindError, Placement, SchemaEnv};

/// The seed of the long reference run that judges runs when no optimal policy is known.
pub const REFERENCE_SEED: u64 = 1_000_001;
/// How far below the reference's best value a greedy action may be and still count as optimal:
/// half an action's cost (near-ties either way are optimal).
pub const TOLERANCE: f64 = 0.05;
/// The reference run explores at this rate throughout.
const REFERENCE_EPSILON: f64 = 0.3;

/// What a learning run produced.
#[derive(Clone, Debug)]
pub struct Learned {
    /// The first seed's schema, with what its searches remember.
    pub schema: Schema,
    pub curves: Vec<Curve>,
    /// Per seed, the episodes until the greedy policy was optimal and stayed so.
    pub to_optimal: Vec<Option<usize>>,
    /// Simulation steps taken by the runs (the reference run's excepted).
    pub steps: u64,
}

/// What a learning run reports as it goes.
#[derive(Debug)]
pub enum Progress<'a> {
    /// The reference model is built: runs are judged in these states.
    Reference {
        episodes: usize,
        judged_in: Vec<State>,
    },
    /// One learning episode of a seed's run done: the curve so far, and what was learned.
    Episode { seed: u64, watch: Watch<'a> },
}

/// Why a learning run did not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LearningError {
    #[error("spec `{spec}`: {source}")]
    Spec {
        spec: String,
        #[source]
        source: SpecBindError,
    },
    #[error("spec `{spec}` uses `{used}`: {source}")]
    Used {
        spec: String,
        used: String,
        #[source]
        source: MemoryError,
    },
    #[error(transparent)]
    Bind(#[from] BindError),
    #[error(transparent)]
    Episode(#[from] EpisodeError),
    #[error("stopped")]
    Stopped,
}

/// A schema's episodes on the direct path, or as actor trees on a node of this process (on a
/// unix socket of its own).
pub fn environment(
    actors: bool,
    model: &Model,
    schema: &Schema,
    lookup: &dyn Fn(&str) -> Result<Schema, MemoryError>,
    placement: Placement,
) -> Result<SchemaEnv, BindError> {
    if !actors {
        return SchemaEnv::new(model, schema, lookup, placement);
    }
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let socket = std::env::temp_dir().join(format!("cb-episodes-{}-{n}.sock", std::process::id()));
    let _ = std::fs::remove_file(&socket);
    let link = format!("unixsock-stream/{}", socket.display());
    SchemaEnv::with_actors(model, schema, lookup, placement, &link)
}

/// Learns `spec` (see the module documentation), with the schemas it uses from `lookup`, on
/// the direct path or as actor trees. The spec is checked, and the schemas it uses found,
/// before anything is learned. `progress` is told of each step and says whether to go on (a
/// run it stops ends with [`LearningError::Stopped`] after the episodes in progress).
///
/// The seeds' runs go `workers` at a time ([`workers`]: one per core), each on an environment
/// of its own, and the reference run (where the spec judges by one) first among them: a seed's
/// episodes are judged as soon as the reference model is there, and all of them before its last
/// episode is reported. What is learned and how it is judged are the same, bit for bit, for any
/// number of workers (a test checks it); only the order in which `progress` hears of the
/// reference and the seeds' episodes interleaves (with one worker, the reference comes first).
pub fn learn(
    spec: &SchemaSpec,
    robots: &[Model],
    lookup: &(dyn Fn(&str) -> Result<Schema, MemoryError> + Sync),
    actors: bool,
    workers: usize,
    progress: impl FnMut(Progress<'_>) -> bool + Send,
) -> Result<Learned, LearningError> {
    let SimSpec {
        model,
        built,
        placement,
    } = specs::bind(spec, robots).map_err(|source| LearningError::Spec {
        spec: spec.name.clone(),
        source,
    })?;
    for used in &spec.schemas {
        lookup(used).map_err(|source| LearningError::Used {
            spec: spec.name.clone(),
            used: used.clone(),
            source,
        })?;
    }
    let (blank, task, config) = (built.schema, built.task, built.config);
    let learning = spec.learning;
    let episodes = learning.episodes;
    let evaluation: Vec<u64> = (0..learning.evaluations).map(|k| 1_000_000 + k).collect();
    let first = learning.first_seed;
    let seeds: Vec<u64> = (first..first.saturating_add(learning.seeds)).collect();
    let progress = Mutex::new(progress);
    let stopped = AtomicBool::new(false);
    // The reference model, once its run is done (`None` if it failed): the seeds' runs start
    // beside it, on the other cores, and judge their episodes when it is there.
    let reference: OnceLock<Option<(Table, Vec<State>)>> = OnceLock::new();
    let reference_run = |long: usize| -> Result<(), LearningError> {
        // Set on every way out, so that no seed waits for it for ever.
        struct Done<'a>(&'a OnceLock<Option<(Table, Vec<State>)>>);
        impl Drop for Done<'_> {
            fn drop(&mut self) {
                let _ = self.0.set(None);
            }
        }
        let done = Done(&reference);
        let mut env = environment(actors, &model, &blank, lookup, placement)?;
        // The judge is the same whatever the runs learn with: Q-learning's exploration
        // spreads over near-equal actions, so each is counted often enough to be judged
        // (a learner that exploits its own model would count the one it prefers).
        let steady = LearnConfig {
            algorithm: Algorithm::QLearning,
            share_dead_ends: false,
            epsilon: Epsilon {
                start: REFERENCE_EPSILON,
                end: REFERENCE_EPSILON,
                episodes: u32::try_from(long).unwrap_or(u32::MAX),
            },
            ..config
        };
        let mut starts: BTreeMap<State, usize> = BTreeMap::new();
        let (experience, _) = train(
            &mut env,
            steady,
            &task,
            REFERENCE_SEED,
            long,
            &[],
            &|_| false,
            |_, e| {
                if let Some(s) = e.states.first() {
                    *starts.entry(s.clone()).or_default() += 1;
                }
            },
        )?;
        // Where episodes usually start (one in twenty or more).
        let starts: Vec<State> = starts
            .into_iter()
            .filter(|(_, n)| *n * 20 >= long)
            .map(|(s, _)| s)
            .collect();
        let table = model_values(&experience, &task, config.gamma);
        let states = decisive_states(&table, &starts, 0.05);
        let _ = done.0.set(Some((table, states.clone())));
        let go = !stopped.load(Ordering::SeqCst)
            && lock(&progress)(Progress::Reference {
                episodes: long,
                judged_in: states,
            });
        if !go {
            stopped.store(true, Ordering::SeqCst);
            return Err(LearningError::Stopped);
        }
        Ok(())
    };
    let judge = Judged {
        judge: &built.judge,
        reference: &reference,
        all: (0..blank.actions.len()).collect(),
    };
    // One seed's run, on an environment of its own: independent of every other seed's.
    let run = |seed: u64| -> Result<SeedRun, LearningError> {
        let mut env = environment(actors, &model, &blank, lookup, placement)?;
        let mut watch = |watch: Watch<'_>| {
            let go = !stopped.load(Ordering::SeqCst)
                && lock(&progress)(Progress::Episode { seed, watch });
            if !go {
                stopped.store(true, Ordering::SeqCst);
            }
            go
        };
        let (table, curve) = train_watched(
            &mut env,
            config,
            &task,
            seed,
            episodes,
            &evaluation,
            &judge,
            &mut watch,
        )?;
        if stopped.load(Ordering::SeqCst) {
            return Err(LearningError::Stopped);
        }
        let schema = (seed == first).then(|| Schema {
            table,
            ..env.with_memory(&blank)
        });
        Ok(SeedRun {
            schema,
            curve,
            steps: env.total_steps(),
        })
    };
    // The reference run (where the spec needs one) is the first job, then the seeds'. A failed
    // job lets the jobs in progress finish (a serial run would have finished the ones before
    // it) and starts no more; the first error in that order wins.
    let long = match &built.judge {
        Judge::Reference { episodes } => Some(*episodes),
        Judge::Optimal(_) => None,
    };
    let jobs: Vec<u64> = (0..seeds.len() as u64 + u64::from(long.is_some())).collect();
    let job = |_: &mut (), k: u64| -> Result<Option<SeedRun>, LearningError> {
        match (long, k) {
            (Some(long), 0) => reference_run(long).map(|()| None),
            (Some(_), k) => run(seeds[k as usize - 1]).map(Some),
            (None, k) => run(seeds[k as usize]).map(Some),
        }
    };
    let runs: Vec<SeedRun> = crate::parallel::over(&jobs, workers, &|| Ok(()), &job)?
        .into_iter()
        .flatten()
        .collect();
    let mut curves = Vec::new();
    let mut kept = None;
    let mut steps = 0u64;
    for run in runs {
        steps += run.steps;
        kept = kept.or(run.schema);
        curves.push(run.curve);
    }
    let mut schema = kept.expect("a spec has at least one seed");
    schema.provenance = Provenance {
        robot: model.name().into(),
        seed: first,
        episodes: episodes as u64,
        config,
        transferred_from: None,
    };
    let to_optimal = curves
        .iter()
        .map(Curve::episodes_to_optimal_policy)
        .collect();
    Ok(Learned {
        schema,
        curves,
        to_optimal,
        steps,
    })
}

/// How the seeds' runs are judged: by the spec's known optimal policy, or against the
/// reference model once its run (beside them, on another core) is done.
struct Judged<'a> {
    judge: &'a Judge,
    reference: &'a OnceLock<Option<(Table, Vec<State>)>>,
    all: Vec<usize>,
}

impl Judged<'_> {
    /// Whether `t` is judged optimal against the reference model (`None`: its run failed, and
    /// the learning run fails with it).
    fn against(reference: &Option<(Table, Vec<State>)>, t: &Table) -> bool {
        reference
            .as_ref()
            .is_some_and(|(best, states)| matches_reference(t, best, states, TOLERANCE))
    }
}

impl Judging for Judged<'_> {
    fn now(&self, t: &Table) -> Option<bool> {
        match self.judge {
            Judge::Optimal(pairs) => Some(
                pairs
                    .iter()
                    .all(|(s, a)| t.greedy(s, &self.all) == Some(*a)),
            ),
            Judge::Reference { .. } => self.reference.get().map(|r| Self::against(r, t)),
        }
    }
    fn at_last(&self, t: &Table) -> bool {
        match self.judge {
            Judge::Optimal(_) => self.now(t).unwrap_or(false),
            Judge::Reference { .. } => Self::against(self.reference.wait(), t),
        }
    }
}

/// One seed's training run.
struct SeedRun {
    /// The first seed's schema, with what its searches remember.
    schema: Option<Schema>,
    curve: Curve,
    steps: u64,
}

fn lock<T: ?Sized>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Why a stored schema could not be run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    #[error("`{schema}` names no robot")]
    NoRobot { schema: String },
    #[error(
        "`{schema}` is bound to `{node}`, not a built-in simulated robot ({}); for another \
         robot give its description file",
        Model::BUILTIN.join(", ")
    )]
    NotSimulated { schema: String, node: String },
    #[error("`{schema}` is bound to `{node}`, not to {robot}: transfer it onto {robot} first")]
    OtherRobot {
        schema: String,
        node: String,
        robot: String,
    },
    #[error("`{schema}` is bound to {} robots ({}): a schema runs on one", nodes.len(), nodes.join(", "))]
    Robots { schema: String, nodes: Vec<String> },
    #[error(transparent)]
    Bind(#[from] BindError),
    #[error(transparent)]
    Episode(#[from] EpisodeError),
}

/// The node a schema's resources are on (every one `<node>/<name>`).
pub fn node_of(schema: &Schema) -> Result<String, EvalError> {
    let nodes: std::collections::BTreeSet<String> = schema
        .bindings()
        .iter()
        .filter_map(|b| Address::parse(b).ok().map(|a| a.node().to_string()))
        .collect();
    let nodes: Vec<String> = nodes.into_iter().collect();
    match &nodes[..] {
        [] => Err(EvalError::NoRobot {
            schema: schema.name.clone(),
        }),
        [node] => Ok(node.clone()),
        _ => Err(EvalError::Robots {
            schema: schema.name.clone(),
            nodes,
        }),
    }
}

/// The simulated robot a schema's resources are on (every one `<robot>/<name>`): one of
/// `robots`, or a built-in one.
pub fn robot_of(schema: &Schema, robots: &[Model]) -> Result<Model, EvalError> {
    let node = node_of(schema)?;
    specs::robot_named(&node, robots).map_err(|_| EvalError::NotSimulated {
        schema: schema.name.clone(),
        node,
    })
}

/// Runs `schema`'s greedy policy (the schemas it uses from `lookup`) on a fresh episode of the
/// robot it is bound to (one of `robots`, or a built-in one) for each of `seeds`, on the direct
/// path or as actor trees; whether each episode reached a goal ([`rate`] gives the fraction).
///
/// Every episode starts from the schema as stored, its searches remembering what it stored
/// (what one episode finds does not help the next), so the episodes are independent and run
/// over the cores ([`workers`]), with the outcomes of a serial run.
pub fn evaluate(
    schema: &Schema,
    robots: &[Model],
    lookup: &(dyn Fn(&str) -> Result<Schema, MemoryError> + Sync),
    seeds: &[u64],
    actors: bool,
) -> Result<Vec<bool>, EvalError> {
    evaluate_on(&robot_of(schema, robots)?, schema, lookup, seeds, actors)
}

/// [`evaluate`] on `model`, which must be the robot the schema is bound to (its node).
pub fn evaluate_on(
    model: &Model,
    schema: &Schema,
    lookup: &(dyn Fn(&str) -> Result<Schema, MemoryError> + Sync),
    seeds: &[u64],
    actors: bool,
) -> Result<Vec<bool>, EvalError> {
    evaluate_over(model, schema, lookup, seeds, actors, workers())
}

/// [`evaluate_on`], `workers` episodes at a time.
pub fn evaluate_over(
    model: &Model,
    schema: &Schema,
    lookup: &(dyn Fn(&str) -> Result<Schema, MemoryError> + Sync),
    seeds: &[u64],
    actors: bool,
    workers: usize,
) -> Result<Vec<bool>, EvalError> {
    let node = node_of(schema)?;
    if node != model.name() {
        return Err(EvalError::OtherRobot {
            schema: schema.name.clone(),
            node,
            robot: model.name().to_string(),
        });
    }
    let placement = Placement::for_schema(model, schema)?;
    // The task's rewards do not change a greedy episode; its length is a learning run's.
    let task = Task {
        goals: schema.goals.clone(),
        goal_reward: 1.0,
        step_reward: -0.1,
        max_actions: 8,
    };
    let make = || -> Result<SchemaEnv, EvalError> {
        Ok(environment(actors, model, schema, lookup, placement)?)
    };
    crate::parallel::over(seeds, workers, &make, &|env, seed| {
        env.restore_memory();
        Ok(greedy_episode(env, &schema.table, &task, seed)?.reached)
    })
}

/// The fraction of `outcomes` that reached a goal.
pub fn rate(outcomes: &[bool]) -> f64 {
    outcomes.iter().filter(|r| **r).count() as f64 / outcomes.len().max(1) as f64
}

/// A schema's greedy success apart over the placements within the arm's reach (by the oracle
/// of [`crate::tasks::reachable`]) and those beyond.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Split {
    /// Episodes that reached a goal, of those whose ball was within reach.
    pub reachable: (usize, usize),
    /// The same of those whose ball was beyond it.
    pub beyond: (usize, usize),
}

impl Split {
    /// `outcomes` (one per episode) split by `reachable` (one per episode).
    pub fn of(outcomes: &[bool], reachable: &[bool]) -> Self {
        let count = |want: bool| {
            let of: Vec<bool> = outcomes
                .iter()
                .zip(reachable)
                .filter(|(_, r)| **r == want)
                .map(|(o, _)| *o)
                .collect();
            (of.iter().filter(|o| **o).count(), of.len())
        };
        Self {
            reachable: count(true),
            beyond: count(false),
        }
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let share = |(n, of): (usize, usize)| {
            if of == 0 {
                "none".to_string()
            } else {
                format!("{:.0}% of {of}", n as f64 * 100.0 / of as f64)
            }
        };
        write!(
            f,
            "{} within reach, {} beyond",
            share(self.reachable),
            share(self.beyond)
        )
    }
}

/// Median, quartiles and range of the episodes each run took until its greedy policy was optimal
/// (and stayed so); a run that never got there counts as more than any that did.
pub fn summary(to_optimal: &[Option<usize>]) -> String {
    let mut all: Vec<Option<usize>> = to_optimal.to_vec();
    // `None` sorts after every `Some`: never is the slowest.
    all.sort_by_key(|x| x.map_or(usize::MAX, |n| n));
    if all.is_empty() {
        return "no runs".into();
    }
    let show = |x: Option<usize>| x.map_or("never".to_string(), |n| n.to_string());
    let q = |f: f64| show(all[((all.len() - 1) as f64 * f).round() as usize]);
    let never = all.iter().filter(|x| x.is_none()).count();
    format!(
        "episodes until the greedy policy is optimal, over {} seeds: median {}, quartiles {}..{}, range {}..{}{}",
        all.len(),
        q(0.5),
        q(0.25),
        q(0.75),
        show(all[0]),
        show(all[all.len() - 1]),
        if never > 0 {
            format!(" ({never} of {} runs never did)", all.len())
        } else {
            String::new()
        }
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> SchemaSpec {
        SchemaSpec::from_toml(text).unwrap()
    }

    fn shipped(name: &str) -> SchemaSpec {
        let path = format!("{}/../specs/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        spec(&std::fs::read_to_string(path).unwrap())
    }

    fn none(n: &str) -> Result<Schema, MemoryError> {
        Err(MemoryError::Missing(n.to_string()))
    }

    #[test]
    fn a_spec_is_learned_over_its_seeds_and_repeats() {
        let mut searchtrack = shipped("searchtrack");
        searchtrack.learning.seeds = 3;
        searchtrack.learning.first_seed = 7;
        searchtrack.learning.episodes = 6;
        let mut episodes = 0;
        let learned = learn(&searchtrack, &[], &none, false, 1, |p| {
            assert!(
                matches!(p, Progress::Episode { .. }),
                "a known optimal policy needs no reference"
            );
            episodes += 1;
            true
        })
        .unwrap();
        assert_eq!(episodes, 18);
        assert_eq!(learned.curves.len(), 3);
        assert_eq!(learned.curves[0].seed, 7, "seeds start at first_seed");
        assert_eq!(learned.schema.provenance.seed, 7);
        assert!(learned.steps > 0);
        // SEARCHTRACK's known optimal policy is found within its episodes, every seed.
        assert!(
            learned.to_optimal.iter().all(Option::is_some),
            "{:?}",
            learned.to_optimal
        );
        let again = learn(&searchtrack, &[], &none, false, 1, |_| true).unwrap();
        assert_eq!(again.schema, learned.schema, "a run repeats for its seeds");
        assert_eq!(again.to_optimal, learned.to_optimal);
        // Seeds run at once, as many workers as seeds or more: the same learning, bit for bit.
        for workers in [2, 5] {
            let parallel = learn(&searchtrack, &[], &none, false, workers, |_| true).unwrap();
            assert_eq!(parallel.schema, learned.schema, "{workers} workers");
            assert_eq!(parallel.to_optimal, learned.to_optimal);
            assert_eq!(parallel.steps, learned.steps);
            let returns = |l: &Learned| -> Vec<Vec<u64>> {
                l.curves
                    .iter()
                    .map(|c| c.returns.iter().map(|r| r.to_bits()).collect())
                    .collect()
            };
            assert_eq!(returns(&parallel), returns(&learned));
        }
    }

    #[test]
    fn without_a_known_optimum_runs_are_judged_against_a_reference_model() {
        let mut searchtrack = shipped("searchtrack");
        searchtrack.judge.optimal.clear();
        searchtrack.judge.reference_episodes = 40;
        searchtrack.learning.seeds = 2;
        searchtrack.learning.episodes = 6;
        let mut judged = None;
        let mut before = 0;
        let serial = learn(&searchtrack, &[], &none, false, 1, |p| {
            match p {
                Progress::Reference {
                    episodes,
                    judged_in,
                } => {
                    assert_eq!(episodes, 40);
                    judged = Some(judged_in);
                }
                Progress::Episode { .. } => before += usize::from(judged.is_none()),
            }
            true
        })
        .unwrap();
        assert!(judged.is_some_and(|states| !states.is_empty()));
        assert_eq!(before, 0, "with one worker the reference comes first");
        // With the reference run beside the seeds' runs, the same judgements; every one made
        // by the time a seed's last episode is reported.
        for workers in [2, 3] {
            let mut last = Vec::new();
            let parallel = learn(&searchtrack, &[], &none, false, workers, |p| {
                if let Progress::Episode { watch, .. } = p
                    && watch.episode + 1 == 6
                {
                    last.push((watch.curve.seed, watch.curve.optimal.clone()));
                }
                true
            })
            .unwrap();
            let optimal = |l: &Learned| -> Vec<Vec<bool>> {
                l.curves.iter().map(|c| c.optimal.clone()).collect()
            };
            assert_eq!(optimal(&parallel), optimal(&serial), "{workers} workers");
            assert_eq!(parallel.to_optimal, serial.to_optimal);
            last.sort();
            let returned: Vec<(u64, Vec<bool>)> = serial
                .curves
                .iter()
                .map(|c| (c.seed, c.optimal.clone()))
                .collect();
            assert_eq!(last, returned, "judged before the last episode is shown");
        }
    }

    #[test]
    fn a_spec_that_uses_a_missing_schema_is_refused_before_learning() {
        let err = learn(&shipped("reachgrab"), &[], &none, false, 1, |_| -> bool {
            panic!("nothing is learned")
        })
        .unwrap_err();
        assert!(
            err.to_string()
                .contains("spec `reachgrab` uses `searchtrack`: no schema `searchtrack`"),
            "{err}"
        );
    }

    #[test]
    fn a_run_told_to_stop_stops_after_the_episode_in_progress() {
        let mut searchtrack = shipped("searchtrack");
        searchtrack.learning.seeds = 5;
        let mut seen = Vec::new();
        let err = learn(&searchtrack, &[], &none, false, 1, |p| {
            if let Progress::Episode { seed, watch } = p {
                seen.push((seed, watch.episode, watch.curve.returns.len()));
            }
            seen.len() < 3
        })
        .unwrap_err();
        assert!(matches!(err, LearningError::Stopped), "{err}");
        assert_eq!(seen, [(0, 0, 1), (0, 1, 2), (0, 2, 3)]);
    }

    #[test]
    fn a_stored_schema_is_run_on_the_robot_it_names_and_a_schema_on_none_is_refused() {
        let mut searchtrack = shipped("searchtrack");
        searchtrack.learning.seeds = 1;
        searchtrack.learning.episodes = 6;
        let learned = learn(&searchtrack, &[], &none, false, 1, |_| true).unwrap();
        assert_eq!(robot_of(&learned.schema, &[]).unwrap().name(), "dexter");
        let rate = super::rate(&evaluate(&learned.schema, &[], &none, &[5, 6, 7], false).unwrap());
        assert!((0.0..=1.0).contains(&rate));
        assert!(rate > 0.5, "a learned SEARCHTRACK finds the ball: {rate}");
        // Each fresh episode starts from the schema as stored: an episode after others is the
        // episode alone, so they run over the cores with a serial run's outcomes.
        let schema = &learned.schema;
        let model = Model::dexter();
        let placement = Placement::for_schema(&model, schema).unwrap();
        let task = Task {
            goals: schema.goals.clone(),
            goal_reward: 1.0,
            step_reward: -0.1,
            max_actions: 8,
        };
        let episode = |env: &mut SchemaEnv, seed: u64| {
            env.restore_memory();
            let e = greedy_episode(env, &schema.table, &task, seed).unwrap();
            (e.states, e.taken, e.ret.to_bits())
        };
        let mut fresh = environment(false, &model, schema, &none, placement).unwrap();
        let alone = episode(&mut fresh, 7);
        let mut used = environment(false, &model, schema, &none, placement).unwrap();
        for seed in [5, 6, 8, 9] {
            episode(&mut used, seed);
        }
        assert!(
            !used.memory().values().all(Vec::is_empty),
            "the episodes before remembered where the ball was"
        );
        assert_eq!(
            episode(&mut used, 7),
            alone,
            "an episode after others is the same"
        );
        let seeds: Vec<u64> = (10..22).collect();
        let serial = evaluate_over(&model, schema, &none, &seeds, false, 1).unwrap();
        for workers in [2, 5] {
            let parallel = evaluate_over(&model, schema, &none, &seeds, false, workers).unwrap();
            assert_eq!(parallel, serial, "{workers} workers");
        }
        let text = serde_json::to_string(&learned.schema).unwrap();
        let elsewhere: Schema = serde_json::from_str(&text.replace("dexter/", "mars/")).unwrap();
        let err = evaluate(&elsewhere, &[], &none, &[1], false).unwrap_err();
        assert!(
            err.to_string()
                .contains("bound to `mars`, not a built-in simulated robot (dexter, ubot5)"),
            "{err}"
        );
    }

    #[test]
    fn the_summary_counts_runs_that_never_got_there_as_slowest() {
        assert_eq!(summary(&[]), "no runs");
        assert_eq!(
            summary(&[Some(3), None, Some(1), Some(2)]),
            "episodes until the greedy policy is optimal, over 4 seeds: median 3, quartiles 2..3, \
             range 1..never (1 of 4 runs never did)"
        );
    }
}
