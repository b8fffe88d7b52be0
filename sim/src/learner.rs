//! The learner as a service: any client starts, watches and stops learning runs of schema specs
//! on a node, and finds the learned schema in the node's schema store.
//!
//! `cb/<node>/manager/learning`, contract `cb.learner`:
//! - `get` → [`LearnerState`]: every run started (its URI, spec, phase, episodes done, error);
//! - `update` or `replace` with [`LearnerRequest`]: `{"start": {"run": "...", "spec": <schema
//!   spec JSON>}}` (episodes as actor trees; `"direct": true` for the direct path) or
//!   `{"stop": "<run>"}`, or `{"evaluate": {"run": "...", "schema": "<stored schema>",
//!   "episodes": 10}}` (its greedy policy run on fresh episodes, nothing learned, as `cb schema
//!   run` does). A run name that is not a URI segment or still running, a spec that does not
//!   check against its robot, one that uses a schema the store lacks, or a schema to evaluate
//!   that the store lacks is refused at once (`invalid_state`, with the reason); a stop ends the
//!   run after the episode in progress;
//! - `drop` is refused (`forbidden`).
//!
//! Each run is served as `cb/<node>/learner/<run>`, contract `cb.learning_run`: its
//! [`RunStatus`] (phase, seed and episode, the current seed's learning curve so far, the runs
//! done and their episodes until optimal, the greedy policy learned so far, the error, the
//! schema saved), published as it learns (at most every 50 ms, and at each change of phase).
//! The first seed's schema is saved to the store when the run is done.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use cb_actors::contract::{self, ServiceKind};
use cb_actors::memory::{Schema, SchemaStore};
use cb_actors::spec::SchemaSpec;
use cb_runtime::node::{Node, NodeError, Service, ServiceError, ServiceHandle};
use cb_runtime::wire::{Contract, Segment};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::learning::{self, LearningError, Progress};
use crate::model::Model;
use crate::specs;

/// The manager's name on its node: `cb/<node>/manager/learning`.
pub const MANAGER: &str = "learning";
/// How often a run's status is published at most while it learns.
const EVERY: Duration = Duration::from_millis(50);

/// A request to the learner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum LearnerRequest {
    Start {
        run: String,
        spec: Box<SchemaSpec>,
        /// Every episode on the direct path rather than as an actor tree (the same episodes,
        /// faster).
        #[serde(default)]
        direct: bool,
    },
    Stop(String),
    /// Runs a stored schema's greedy policy on fresh episodes (seeds `2000000..`, as
    /// `cb schema run`), learning nothing.
    Evaluate {
        run: String,
        schema: String,
        #[serde(default = "default_trials")]
        episodes: u64,
        #[serde(default)]
        direct: bool,
    },
}

fn default_trials() -> u64 {
    10
}

/// The most episodes one evaluation takes.
const MAX_TRIALS: u64 = 1000;

/// Where a run is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunPhase {
    /// Building the reference model that judges the runs.
    Judging,
    Learning,
    /// Running a stored schema's greedy policy (an evaluation).
    Evaluating,
    /// Learned, and its schema saved (or evaluated).
    Done,
    Stopped,
    Failed,
}

/// A run as the learner lists it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub uri: String,
    /// The schema the spec names.
    pub schema: String,
    pub phase: RunPhase,
    /// Learning episodes done, over every seed.
    pub done: u64,
    pub total: u64,
    #[serde(default)]
    pub error: Option<String>,
}

/// The learner's state.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnerState {
    pub runs: BTreeMap<String, RunSummary>,
}

/// One run's status (see the module documentation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunStatus {
    pub run: String,
    pub schema: String,
    pub phase: RunPhase,
    /// The seed learning now (or last).
    pub seed: u64,
    /// Episodes of the current seed's run done.
    pub episode: usize,
    pub episodes: usize,
    pub seeds: u64,
    /// Learning episodes done, over every seed.
    pub done: u64,
    /// The current seed's greedy evaluation return after each episode so far.
    pub returns: Vec<f64>,
    /// Per seed done, the episodes until its greedy policy was optimal (`null`: never).
    pub to_optimal: Vec<Option<usize>>,
    /// The greedy action learned so far in each state the current seed's run has seen.
    pub policy: BTreeMap<String, String>,
    #[serde(default)]
    pub error: Option<String>,
    /// The schema saved in the store when the run is done.
    #[serde(default)]
    pub saved: Option<String>,
    /// An evaluation's episodes so far (absent from a learning run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub evaluation: Option<Evaluation>,
}

impl RunStatus {
    /// A run of `schema` at its start: nothing done yet.
    fn new(
        run: &str,
        schema: &str,
        phase: RunPhase,
        seed: u64,
        episodes: usize,
        seeds: u64,
    ) -> Self {
        Self {
            run: run.to_string(),
            schema: schema.to_string(),
            phase,
            seed,
            episode: 0,
            episodes,
            seeds,
            done: 0,
            returns: Vec::new(),
            to_optimal: Vec::new(),
            policy: BTreeMap::new(),
            error: None,
            saved: None,
            evaluation: None,
        }
    }
}

/// How a stored schema's greedy policy did on fresh episodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Evaluation {
    pub episodes: u64,
    /// Episodes run so far.
    pub done: u64,
    /// Of those, the episodes that reached a goal.
    pub reached: u64,
}

/// The learner service on a node; dropping it withdraws the manager (running runs go on until
/// done or stopped, then withdraw their own services).
#[derive(Debug)]
pub struct Learner {
    _handle: ServiceHandle,
}

/// Serves the learner on `node`, saving what it learns to the store in `store`; it learns and
/// runs schemas on `robots` (the robot the node serves, say) and on the built-in ones.
pub fn serve_learner(
    node: &Arc<Node>,
    store: PathBuf,
    robots: Vec<Model>,
) -> Result<Learner, NodeError> {
    let service = ManagerService {
        node: Arc::clone(node),
        robots: robots.into(),
        handles: Arc::default(),
        store,
        state: Arc::new(Mutex::new(LearnerState::default())),
        runs: BTreeMap::new(),
    };
    let handle = node.serve(ServiceKind::Manager.as_str(), MANAGER, service)?;
    Ok(Learner { _handle: handle })
}

/// The services of runs that ended, by run name.
type Handles = Arc<Mutex<BTreeMap<String, ServiceHandle>>>;

struct ManagerService {
    node: Arc<Node>,
    /// The robots beside the built-in ones.
    robots: Arc<[Model]>,
    handles: Handles,
    store: PathBuf,
    state: Arc<Mutex<LearnerState>>,
    /// Each run's stop flag.
    runs: BTreeMap<String, Arc<AtomicBool>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Service for ManagerService {
    fn contract(&self) -> Contract {
        contract::of(contract::names::LEARNER)
    }
    fn type_name(&self) -> String {
        "learner".into()
    }
    fn get(&self) -> Value {
        serde_json::to_value(&*lock(&self.state)).expect("learner states serialize")
    }
    fn replace(&mut self, state: Value) -> Result<(), ServiceError> {
        let request: LearnerRequest = serde_json::from_value(state).map_err(|e| {
            ServiceError::invalid_state(format!(
                "the learner takes {{\"start\": {{\"run\": ..., \"spec\": ...}}}}, {{\"evaluate\": {{\"run\": ..., \"schema\": ...}}}} or {{\"stop\": run}}: {e}"
            ))
        })?;
        match request {
            LearnerRequest::Stop(run) => match self.runs.get(&run) {
                Some(stop) => {
                    stop.store(true, Ordering::SeqCst);
                    Ok(())
                }
                None => Err(ServiceError::invalid_state(format!("no run `{run}`"))),
            },
            LearnerRequest::Start { run, spec, direct } => self.start(run, *spec, !direct),
            LearnerRequest::Evaluate {
                run,
                schema,
                episodes,
                direct,
            } => self.evaluate(run, &schema, episodes, !direct),
        }
    }
    fn update(&mut self, patch: Value) -> Result<(), ServiceError> {
        self.replace(patch)
    }
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        Err(ServiceError::forbidden(
            "the learner belongs to its node: a client cannot drop it",
        ))
    }
}

impl ManagerService {
    /// Checks the run and its spec, then learns on a thread of its own (its episodes as actor
    /// trees, or on the direct path).
    fn start(&mut self, run: String, spec: SchemaSpec, actors: bool) -> Result<(), ServiceError> {
        self.check_free(&run)?;
        let bound = specs::bind(&spec, &self.robots)
            .map_err(|e| ServiceError::invalid_state(format!("spec `{}`: {e}", spec.name)))?;
        let names: Vec<String> = bound
            .built
            .schema
            .actions
            .iter()
            .map(|a| a.name().to_string())
            .collect();
        let store = SchemaStore::open(&self.store).map_err(ServiceError::invalid_state)?;
        for used in &spec.schemas {
            store.load_used(used).map_err(|e| {
                ServiceError::invalid_state(format!("spec `{}` uses `{used}`: {e}", spec.name))
            })?;
        }
        let uri = self.uri_of(&run)?;
        let l = spec.learning;
        let phase = if spec.judge.optimal.is_empty() {
            RunPhase::Judging
        } else {
            RunPhase::Learning
        };
        let status = RunStatus::new(&run, &spec.name, phase, l.first_seed, l.episodes, l.seeds);
        let job = self.job(uri, status, actors);
        std::thread::Builder::new()
            .name(format!("cb-learn-{run}"))
            .spawn(move || job.run(&spec, &store, &names))
            .map_err(|e| ServiceError::invalid_state(format!("cannot start run `{run}`: {e}")))?;
        Ok(())
    }

    /// Refuses a run name that is not a URI segment, or of a run still going.
    fn check_free(&self, run: &str) -> Result<(), ServiceError> {
        Segment::new(run).map_err(|e| ServiceError::invalid_state(format!("run `{run}`: {e}")))?;
        let running = lock(&self.state).runs.get(run).is_some_and(|r| {
            matches!(
                r.phase,
                RunPhase::Judging | RunPhase::Learning | RunPhase::Evaluating
            )
        });
        if running {
            return Err(ServiceError::invalid_state(format!(
                "run `{run}` is still running: stop it first"
            )));
        }
        Ok(())
    }

    /// The run's URI on this node.
    fn uri_of(&self, run: &str) -> Result<cb_runtime::wire::Uri, ServiceError> {
        cb_runtime::wire::Uri::new(
            self.node.name().as_str(),
            ServiceKind::Learner.as_str(),
            run,
        )
        .map_err(ServiceError::invalid_state)
    }

    /// Lists the run, arms its stop flag, and makes the job that runs it.
    fn job(&mut self, uri: cb_runtime::wire::Uri, status: RunStatus, actors: bool) -> Job {
        let run = status.run.clone();
        lock(&self.state)
            .runs
            .insert(run.clone(), summary(&uri, &status));
        let stop = Arc::new(AtomicBool::new(false));
        self.runs.insert(run.clone(), Arc::clone(&stop));
        // A run of the same name that ended: its service goes, for the new one.
        lock(&self.handles).remove(&run);
        Job {
            node: Arc::clone(&self.node),
            handles: Arc::clone(&self.handles),
            uri,
            listing: Arc::clone(&self.state),
            status: Arc::new(Mutex::new(status)),
            stop,
            actors,
            robots: Arc::clone(&self.robots),
        }
    }

    /// Checks the run and the stored schema, then runs its greedy policy on a thread of its own.
    fn evaluate(
        &mut self,
        run: String,
        name: &str,
        episodes: u64,
        actors: bool,
    ) -> Result<(), ServiceError> {
        self.check_free(&run)?;
        if !(1..=MAX_TRIALS).contains(&episodes) {
            return Err(ServiceError::invalid_state(format!(
                "an evaluation takes 1 to {MAX_TRIALS} episodes, not {episodes}"
            )));
        }
        let store = SchemaStore::open(&self.store).map_err(ServiceError::invalid_state)?;
        let schema = store
            .load(name)
            .map_err(|e| ServiceError::invalid_state(format!("schema `{name}`: {e}")))?;
        learning::robot_of(&schema, &self.robots)
            .map_err(|e| ServiceError::invalid_state(format!("schema `{name}`: {e}")))?;
        let uri = self.uri_of(&run)?;
        let episodes_now = usize::try_from(episodes).unwrap_or(usize::MAX);
        let mut status = RunStatus::new(
            &run,
            name,
            RunPhase::Evaluating,
            TRIAL_SEEDS,
            episodes_now,
            1,
        );
        status.evaluation = Some(Evaluation {
            episodes,
            done: 0,
            reached: 0,
        });
        let job = self.job(uri, status, actors);
        std::thread::Builder::new()
            .name(format!("cb-eval-{run}"))
            .spawn(move || job.evaluate(&schema, &store, episodes))
            .map_err(|e| ServiceError::invalid_state(format!("cannot start run `{run}`: {e}")))?;
        Ok(())
    }
}

/// The first seed of an evaluation's episodes (those of `cb schema run`).
pub const TRIAL_SEEDS: u64 = 2_000_000;

fn summary(uri: &cb_runtime::wire::Uri, s: &RunStatus) -> RunSummary {
    RunSummary {
        uri: uri.to_string(),
        schema: s.schema.clone(),
        phase: s.phase,
        done: s.done,
        total: s.seeds * s.episodes as u64,
        error: s.error.clone(),
    }
}

/// One run, on its own thread.
struct Job {
    node: Arc<Node>,
    handles: Handles,
    uri: cb_runtime::wire::Uri,
    listing: Arc<Mutex<LearnerState>>,
    status: Arc<Mutex<RunStatus>>,
    stop: Arc<AtomicBool>,
    actors: bool,
    robots: Arc<[Model]>,
}

impl Job {
    /// Serves the run's status; `None` (the run failed, and says so) if it cannot be served.
    fn serve(&self) -> Option<ServiceHandle> {
        let served = self.node.serve_as_actor(
            self.uri.kind.as_str(),
            self.uri.name.as_str(),
            RunService(Arc::clone(&self.status)),
        );
        match served {
            Ok(h) => Some(h),
            Err(e) => {
                self.finish(
                    RunPhase::Failed,
                    Some(format!("cannot serve the run: {e}")),
                    None,
                    None,
                );
                self.publish(None);
                None
            }
        }
    }

    /// Runs `schema`'s greedy policy on `episodes` fresh episodes, one at a time, publishing
    /// each outcome.
    fn evaluate(self, schema: &Schema, store: &SchemaStore, episodes: u64) {
        let Some(handle) = self.serve() else { return };
        self.publish(Some(&handle));
        let lookup = |n: &str| store.load_used(n);
        let mut published = Instant::now() - EVERY;
        let mut outcome = (RunPhase::Done, None);
        for k in 0..episodes {
            if self.stop.load(Ordering::SeqCst) {
                outcome = (RunPhase::Stopped, None);
                break;
            }
            match learning::evaluate(
                schema,
                &self.robots,
                &lookup,
                &[TRIAL_SEEDS + k],
                self.actors,
            )
            .map(|o| learning::rate(&o))
            {
                Ok(rate) => {
                    let mut s = lock(&self.status);
                    s.episode = usize::try_from(k + 1).unwrap_or(usize::MAX);
                    s.done = k + 1;
                    if let Some(e) = &mut s.evaluation {
                        e.done = k + 1;
                        e.reached += u64::from(rate > 0.5);
                    }
                }
                Err(e) => {
                    outcome = (RunPhase::Failed, Some(e.to_string()));
                    break;
                }
            }
            if published.elapsed() >= EVERY {
                published = Instant::now();
                self.publish(Some(&handle));
            }
        }
        self.finish(outcome.0, outcome.1, None, None);
        self.publish(Some(&handle));
        lock(&self.handles).insert(self.uri.name.to_string(), handle);
    }

    /// Learns `spec`; `names` are its schema's actions, by index, for the greedy policy.
    fn run(self, spec: &SchemaSpec, store: &SchemaStore, names: &[String]) {
        let Some(handle) = self.serve() else { return };
        let handle = Some(handle);
        // Watchers see the run from its start (a reference run to judge by can take a while).
        self.publish(handle.as_ref());
        let mut published = Instant::now() - EVERY;
        let lookup = |n: &str| store.load_used(n);
        // One seed at a time: the run's status follows one seed's curve.
        let result = learning::learn(spec, &self.robots, &lookup, self.actors, 1, |p| {
            let changed = {
                let mut s = lock(&self.status);
                let before = s.phase;
                match p {
                    Progress::Reference { .. } => s.phase = RunPhase::Learning,
                    Progress::Episode { seed, watch } => {
                        s.seed = seed;
                        s.episode = watch.episode + 1;
                        s.done += 1;
                        s.returns = watch.curve.returns.clone();
                        if s.episode == s.episodes {
                            s.to_optimal.push(watch.curve.episodes_to_optimal_policy());
                        }
                        let all: Vec<usize> = (0..watch.table.actions).collect();
                        s.policy = watch
                            .table
                            .values
                            .keys()
                            .filter_map(|state| {
                                let a = watch.table.greedy(state, &all)?;
                                Some((state.to_string(), names.get(a)?.clone()))
                            })
                            .collect();
                    }
                }
                s.phase != before
            };
            if changed || published.elapsed() >= EVERY {
                published = Instant::now();
                self.publish(handle.as_ref());
            }
            !self.stop.load(Ordering::SeqCst)
        });
        let (phase, error, saved, learned) = match result {
            Ok(learned) => match store.save(&learned.schema) {
                Ok(_) => (
                    RunPhase::Done,
                    None,
                    Some(learned.schema.name.clone()),
                    Some(learned),
                ),
                Err(e) => (
                    RunPhase::Failed,
                    Some(format!("cannot save: {e}")),
                    None,
                    None,
                ),
            },
            Err(LearningError::Stopped) => (RunPhase::Stopped, None, None, None),
            Err(e) => (RunPhase::Failed, Some(e.to_string()), None, None),
        };
        self.finish(phase, error, saved, learned.map(|l| l.to_optimal));
        self.publish(handle.as_ref());
        // The run's service stays with the learner, so its outcome can be read.
        if let Some(handle) = handle {
            lock(&self.handles).insert(self.uri.name.to_string(), handle);
        }
    }

    fn finish(
        &self,
        phase: RunPhase,
        error: Option<String>,
        saved: Option<String>,
        to_optimal: Option<Vec<Option<usize>>>,
    ) {
        let mut s = lock(&self.status);
        s.phase = phase;
        s.error = error;
        s.saved = saved;
        if let Some(t) = to_optimal {
            s.to_optimal = t;
        }
    }

    fn publish(&self, handle: Option<&ServiceHandle>) {
        let status = lock(&self.status).clone();
        lock(&self.listing)
            .runs
            .insert(status.run.clone(), summary(&self.uri, &status));
        if let Some(h) = handle {
            h.notify(serde_json::to_value(&status).expect("statuses serialize"));
        }
    }
}

/// A run's status, read-only.
struct RunService(Arc<Mutex<RunStatus>>);

impl Service for RunService {
    fn contract(&self) -> Contract {
        contract::of(contract::names::LEARNING_RUN)
    }
    fn type_name(&self) -> String {
        "learning_run".into()
    }
    fn get(&self) -> Value {
        serde_json::to_value(&*lock(&self.0)).expect("statuses serialize")
    }
    fn replace(&mut self, _: Value) -> Result<(), ServiceError> {
        Err(ServiceError::invalid_state(
            "a run's status is read-only; stop it through cb/<node>/manager/learning",
        ))
    }
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        Err(ServiceError::forbidden(
            "a run belongs to its learner: stop it through cb/<node>/manager/learning",
        ))
    }
}
