//! Control laws live: a law's controllers bound by URI to sensors, references and effectors on
//! any node, cycled by a supervisor.
//!
//! [`LawRunner`] is one law's control cycle: it resolves each resource the law names
//! (`<node>/<name>`) to its service, reads its contract and type, and type-checks the law at
//! bind time ([`LawRunner::bind`]). Each [`cycle`](LawRunner::cycle) gathers every feedback,
//! reference and effector state at once (join semantics: the cycle waits for all of them, each
//! under a timeout), steps the bound law on that snapshot (nullspace composition, step bounds,
//! joint limits — `cb_services::BoundLaw`), and commands the effectors. A resource that does not
//! answer reads as absent: its controllers report `-` and send no command, and the effectors'
//! watchdogs hold them.
//!
//! [`Law::start`] runs a runner as a supervisor task on the node and serves it: the law at
//! `cb/<node>/law/<name>` ([`LawStatus`], published every cycle; `replace` with a new law swaps
//! it between cycles; `drop` stops it) and each controller at
//! `cb/<node>/controller/<name>.<priority>` ([`ControllerStatus`]).
//!
//! **Restart strategy: one-for-one with a limit.** A controller fails when a cycle finds its data
//! inconsistent (a signal of the wrong type or shape, a reply that breaks its contract, a
//! non-finite step). Only the failed controllers are restarted: their counts go up, the law is
//! resolved and bound again (so a robot that came back with a changed resource is re-read), and
//! the other controllers keep their `phidot` history. A controller restarted more than
//! [`LawConfig::max_restarts`] times within [`LawConfig::restart_window`] cycles is removed from
//! the law; a law with no controller left fails. Lost data is not a failure (see above).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use cb_runtime::node::{Node, NodeError, Service, ServiceError, ServiceHandle};
use cb_runtime::wire::{Contract, Operation, Uri};
use cb_services::control::{EffectorState, LawError, StepError};
use cb_services::kinematics::JointRange;
use cb_services::math::DMatrix;
use cb_services::{
    BoundLaw, ControlLaw, ControllerSpec, Plant, Predicate, Resource, ResourceName, ResourceSet,
    Role, Signal, SignalType, State, Step,
};
use serde_json::Value;
use tokio::sync::mpsc;
use tokio::task::JoinSet;

use crate::contract::{
    self, Address, AddressError, Command, ControllerStatus, EffectorStatus, LawPhase, LawSource,
    LawStatus, SensorState, ServiceKind, SetLaw,
};
use crate::syntax;

/// How a law cycles and supervises its controllers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LawConfig {
    /// Time between cycles (wall clock).
    pub period: Duration,
    /// How long a cycle waits for each resource before reading it as lost.
    pub call_timeout: Duration,
    /// How long binding waits for each resource to answer (a peer that has just connected may
    /// take a moment before its queries are routed).
    pub bind_timeout: Duration,
    /// Restarts allowed per controller within `restart_window` cycles before it is removed.
    pub max_restarts: u32,
    pub restart_window: u64,
}

impl Default for LawConfig {
    fn default() -> Self {
        Self {
            period: Duration::from_millis(10),
            call_timeout: Duration::from_millis(250),
            bind_timeout: Duration::from_secs(3),
            max_restarts: 3,
            restart_window: 100,
        }
    }
}

/// Why a law could not be bound.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BindError {
    #[error(transparent)]
    Address(#[from] AddressError),
    #[error("no {kind} `{name}` is served (looked for `{uri}`){}", known_list(.known))]
    Unknown {
        name: ResourceName,
        kind: ServiceKind,
        uri: Uri,
        known: Vec<String>,
    },
    #[error("`{uri}` does not answer as a {kind}: {reason}")]
    Contract {
        uri: Uri,
        kind: ServiceKind,
        reason: String,
    },
    #[error(transparent)]
    Law(#[from] LawError),
    #[error(transparent)]
    Syntax(#[from] syntax::SyntaxError),
    #[error(transparent)]
    Node(#[from] NodeError),
}

fn known_list(known: &[String]) -> String {
    if known.is_empty() {
        "; that node serves none".into()
    } else {
        format!("; that node serves: {}", known.join(", "))
    }
}

/// One resource the law reads or commands.
#[derive(Clone, Debug)]
struct Bound {
    address: Address,
    uri: Uri,
    role: Role,
}

impl Bound {
    fn name(&self) -> &ResourceName {
        self.address.name()
    }
}

/// Why a running law could not be changed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SetLawError {
    /// The new law does not bind; the old one keeps running.
    #[error(transparent)]
    Bind(#[from] BindError),
    #[error("the law has stopped")]
    Stopped,
}

/// A cycle's view of the robot: signals, Jacobians and effector states, as the law's [`Plant`].
/// The runner gathers it from services; [`Snapshot::of_robot`] reads it straight from a robot
/// in this process (the direct path, for benchmarks and fast loops).
#[derive(Debug, Default)]
pub struct Snapshot {
    signals: BTreeMap<ResourceName, Signal>,
    jacobians: BTreeMap<(ResourceName, ResourceName), DMatrix<f64>>,
    effectors: BTreeMap<ResourceName, (Vec<f64>, Vec<JointRange>)>,
}

impl Snapshot {
    /// Adds (or replaces) a signal, for references that live with the caller rather than the
    /// robot.
    pub fn insert_signal(&mut self, name: ResourceName, signal: Signal) {
        self.signals.insert(name, signal);
    }

    /// The current state of every resource in `resources` on `robot`, under the robot's own
    /// (local) names; a resource the robot does not have is left out (it reads as absent).
    pub fn of_robot(robot: &dyn crate::Robot, resources: &ResourceSet) -> Self {
        let mut snapshot = Self::default();
        for r in resources.resources() {
            if r.role == Role::Effector {
                if let Some(e) = robot.effector(&r.name)
                    && let Ok(state) = effector_state(&e)
                {
                    snapshot.effectors.insert(r.name.clone(), state);
                }
                continue;
            }
            let Some(sensed) = robot.sense(&r.name) else {
                continue;
            };
            if let Some(value) = sensed.value {
                snapshot.signals.insert(r.name.clone(), value);
            }
            for (effector, j) in sensed.jacobians {
                snapshot.jacobians.insert((r.name.clone(), effector), j);
            }
        }
        snapshot
    }
}

impl Plant for Snapshot {
    fn signal(&self, name: &ResourceName) -> Option<&Signal> {
        self.signals.get(name)
    }
    fn jacobian(&self, signal: &ResourceName, effector: &ResourceName) -> Option<DMatrix<f64>> {
        self.jacobians
            .get(&(signal.clone(), effector.clone()))
            .cloned()
    }
    fn effector(&self, name: &ResourceName) -> Option<EffectorState<'_>> {
        self.effectors.get(name).map(|(p, r)| EffectorState {
            position: p,
            ranges: r,
        })
    }
}

/// What reading one resource gave.
enum Read {
    Sensor(SensorState),
    Effector(EffectorStatus),
    /// Lost: no answer, an error reply, or a timeout.
    Lost,
    /// An answer that breaks the contract.
    Broken(String),
}

/// The outcome of one cycle.
#[derive(Clone, Debug, PartialEq)]
pub enum Cycle {
    /// The law stepped and its commands were sent.
    Stepped(Step),
    /// The robot's clock has not moved since the last cycle: nothing to do.
    Idle,
    /// Some controllers failed; see the module documentation for what was done.
    Failed {
        controllers: Vec<ControllerSpec>,
        error: String,
    },
}

/// One law's control cycle against services (see the module documentation).
#[derive(Debug)]
pub struct LawRunner {
    node: Arc<Node>,
    config: LawConfig,
    bound: BoundLaw,
    resources: Vec<Bound>,
    set: ResourceSet,
    last_time: Option<f64>,
    cycle: u64,
    restarts: Vec<u32>,
    clean_cycles: u64,
    removed: Vec<String>,
    /// Every controller was removed by the restart limit.
    failed: bool,
}

impl LawRunner {
    /// Resolves the law's resources and type-checks it.
    pub async fn bind(
        node: Arc<Node>,
        law: ControlLaw,
        config: LawConfig,
    ) -> Result<Self, BindError> {
        let (set, resources) = resolve(&node, &law, config.bind_timeout).await?;
        let n = law.controllers.len();
        let bound = BoundLaw::bind(law, &set)?;
        Ok(Self {
            node,
            config,
            bound,
            resources,
            set,
            last_time: None,
            cycle: 0,
            restarts: vec![0; n],
            clean_cycles: 0,
            removed: Vec::new(),
            failed: false,
        })
    }

    pub fn law(&self) -> &ControlLaw {
        self.bound.law()
    }

    /// The typed resources the law is bound to.
    pub fn resources(&self) -> &ResourceSet {
        &self.set
    }

    pub fn restarts(&self) -> &[u32] {
        &self.restarts
    }

    /// Controllers removed by the restart limit, with their last error.
    pub fn removed(&self) -> &[String] {
        &self.removed
    }

    /// Whether every controller was removed by the restart limit (the law cannot go on).
    pub fn is_failed(&self) -> bool {
        self.failed
    }

    /// The robot clock at the last cycle that stepped.
    pub fn time(&self) -> Option<f64> {
        self.last_time
    }

    pub fn cycles(&self) -> u64 {
        self.cycle
    }

    /// Replaces the law between cycles (controllers added, reordered, removed); controllers that
    /// stay keep their `phidot` history and restart counts. On error the old law keeps running.
    pub async fn rebind(&mut self, law: ControlLaw) -> Result<(), BindError> {
        let (set, resources) = resolve(&self.node, &law, self.config.bind_timeout).await?;
        let old: Vec<ControllerSpec> = self.specs();
        self.bound.rebind(law, &set)?;
        self.restarts = self
            .specs()
            .iter()
            .map(|s| {
                old.iter()
                    .position(|o| o == s)
                    .map_or(0, |i| self.restarts[i])
            })
            .collect();
        self.set = set;
        self.resources = resources;
        Ok(())
    }

    fn specs(&self) -> Vec<ControllerSpec> {
        self.bound
            .law()
            .controllers
            .iter()
            .map(|e| e.controller.clone())
            .collect()
    }

    /// Reads every resource at once, each under the call timeout.
    async fn gather(&self) -> Vec<(Bound, Read)> {
        let mut set = JoinSet::new();
        for (i, b) in self.resources.iter().enumerate() {
            let node = Arc::clone(&self.node);
            let (uri, role, timeout) = (b.uri.clone(), b.role, self.config.call_timeout);
            set.spawn(async move {
                let reply = tokio::time::timeout(timeout, node.call(&uri, Operation::Get)).await;
                let read = match reply {
                    Ok(Ok(value)) => decode(role, value),
                    Ok(Err(e)) => {
                        tracing::debug!(%uri, "lost: {e}");
                        Read::Lost
                    }
                    Err(_) => Read::Lost,
                };
                (i, read)
            });
        }
        let mut reads: Vec<Option<Read>> = (0..self.resources.len()).map(|_| None).collect();
        while let Some(done) = set.join_next().await {
            if let Ok((i, read)) = done {
                reads[i] = Some(read);
            }
        }
        self.resources
            .iter()
            .cloned()
            .zip(reads.into_iter().map(|r| r.unwrap_or(Read::Lost)))
            .collect()
    }

    /// Runs one cycle: gather, step, command. Failures are the cycle's outcome
    /// ([`Cycle::Failed`]), handled by the restart strategy, not errors of the call.
    pub async fn cycle(&mut self) -> Cycle {
        let reads = self.gather().await;
        let mut snapshot = Snapshot::default();
        let mut time: Option<f64> = None;
        let mut broken: Vec<(ResourceName, String)> = Vec::new();
        for (b, read) in reads {
            match read {
                Read::Sensor(s) => {
                    if let Some(st) = s.time {
                        time = Some(time.map_or(st, |t: f64| t.max(st)));
                    }
                    if let Err(reason) = self.take_sensor(&b, s, &mut snapshot) {
                        broken.push((b.name().clone(), reason));
                    }
                }
                Read::Effector(e) => {
                    time = Some(time.map_or(e.time, |t: f64| t.max(e.time)));
                    match effector_state(&e) {
                        Ok(state) => {
                            snapshot.effectors.insert(b.name().clone(), state);
                        }
                        Err(reason) => broken.push((b.name().clone(), reason.to_string())),
                    }
                }
                Read::Broken(reason) => broken.push((b.name().clone(), reason)),
                Read::Lost => {}
            }
        }
        if let Some((name, reason)) = broken.into_iter().next() {
            let error = format!("`{name}`: {reason}");
            return self.fail(Some(&name), error).await;
        }
        // Step with the robot's clock; a clock that went back is a robot that restarted.
        let dt = match (time, self.last_time) {
            (Some(t), Some(last)) if t == last => return Cycle::Idle,
            (Some(t), Some(last)) if t > last => t - last,
            _ => self.config.period.as_secs_f64(),
        };
        if time.is_some() {
            self.last_time = time;
        }
        let step = match self.bound.step(&snapshot, dt) {
            Ok(step) => step,
            Err(e) => {
                let name = match &e {
                    StepError::Plant { name, .. } => Some(name.clone()),
                    _ => None,
                };
                return self.fail(name.as_ref(), e.to_string()).await;
            }
        };
        self.cycle += 1;
        self.clean_cycles += 1;
        if self.clean_cycles >= self.config.restart_window {
            self.restarts.iter_mut().for_each(|r| *r = 0);
        }
        self.command(&step).await;
        Cycle::Stepped(step)
    }

    fn take_sensor(
        &self,
        b: &Bound,
        s: SensorState,
        snapshot: &mut Snapshot,
    ) -> Result<(), String> {
        let Some(values) = s.value else {
            return Ok(());
        };
        let signal = Signal::new(s.ty, values).map_err(|e| e.to_string())?;
        snapshot.signals.insert(b.name().clone(), signal);
        for block in s.jacobians {
            let effector = b
                .address
                .sibling(&block.effector)
                .map_err(|e| e.to_string())?;
            let j = block.jacobian.to_dmatrix().map_err(|e| e.to_string())?;
            snapshot
                .jacobians
                .insert((b.name().clone(), effector.name().clone()), j);
        }
        Ok(())
    }

    /// Sends each effector its command, all at once; an effector that does not take it holds by
    /// its watchdog.
    async fn command(&self, step: &Step) {
        let mut set = JoinSet::new();
        for cmd in &step.commands {
            let Some(b) = self.resources.iter().find(|b| b.name() == &cmd.effector) else {
                continue;
            };
            let node = Arc::clone(&self.node);
            let uri = b.uri.clone();
            let patch = serde_json::to_value(Command {
                command: cmd.position.clone(),
            })
            .expect("commands serialize");
            let timeout = self.config.call_timeout;
            set.spawn(async move {
                let op = Operation::Update { patch };
                match tokio::time::timeout(timeout, node.call(&uri, op)).await {
                    Ok(Ok(_)) => {}
                    Ok(Err(e)) => tracing::debug!(%uri, "command not taken: {e}"),
                    Err(_) => tracing::debug!(%uri, "command timed out"),
                }
            });
        }
        while set.join_next().await.is_some() {}
    }

    /// Commands every reachable effector to stay where it is (a clean stop).
    pub async fn hold(&self) {
        let reads = self.gather().await;
        let commands = reads
            .into_iter()
            .filter_map(|(b, r)| match r {
                Read::Effector(e) => Some(cb_services::control::EffectorCommand {
                    effector: b.name().clone(),
                    position: e.position,
                }),
                _ => None,
            })
            .collect();
        let step = Step {
            commands,
            controllers: Vec::new(),
            state: State(Vec::new()),
        };
        self.command(&step).await;
    }

    /// One-for-one: the controllers that use `name` (all of them when `None`) are restarted or,
    /// past the limit, removed.
    async fn fail(&mut self, name: Option<&ResourceName>, error: String) -> Cycle {
        self.clean_cycles = 0;
        let specs = self.specs();
        let failed: Vec<usize> = (0..specs.len())
            .filter(|&i| name.is_none_or(|n| uses(&specs[i], n)))
            .collect();
        tracing::warn!(%error, failed = failed.len(), "controllers failed");
        let mut keep = Vec::new();
        for (i, entry) in self.bound.law().controllers.iter().enumerate() {
            if failed.contains(&i) {
                self.restarts[i] += 1;
                if self.restarts[i] > self.config.max_restarts {
                    self.removed.push(format!(
                        "{}: {error}",
                        syntax::print_controller(&entry.controller)
                    ));
                    continue;
                }
            }
            keep.push(entry.clone());
        }
        let outcome = Cycle::Failed {
            controllers: failed.iter().map(|&i| specs[i].clone()).collect(),
            error: error.clone(),
        };
        if keep.is_empty() {
            self.failed = true;
            return outcome;
        }
        let mut law = self.bound.law().clone();
        law.controllers = keep;
        if let Err(e) = self.rebind(law).await {
            tracing::warn!("restart: cannot bind again yet: {e}");
        }
        outcome
    }
}

fn uses(spec: &ControllerSpec, name: &ResourceName) -> bool {
    &spec.feedback == name || spec.reference.as_ref() == Some(name) || &spec.effector == name
}

fn decode(role: Role, value: Value) -> Read {
    match role {
        Role::Effector => match serde_json::from_value::<EffectorStatus>(value) {
            Ok(e) => Read::Effector(e),
            Err(e) => Read::Broken(format!("not an effector state: {e}")),
        },
        Role::Feedback | Role::Reference => match serde_json::from_value::<SensorState>(value) {
            Ok(s) => Read::Sensor(s),
            Err(e) => Read::Broken(format!("not a sensor state: {e}")),
        },
    }
}

fn effector_state(e: &EffectorStatus) -> Result<(Vec<f64>, Vec<JointRange>), contract::ShapeError> {
    let ranges = e
        .ranges
        .iter()
        .map(|r| r.to_range())
        .collect::<Result<Vec<_>, _>>()?;
    Ok((e.position.clone(), ranges))
}

/// Finds each resource of `law`, reads its type, and builds the resource set it binds against.
async fn resolve(
    node: &Arc<Node>,
    law: &ControlLaw,
    timeout: Duration,
) -> Result<(ResourceSet, Vec<Bound>), BindError> {
    let mut wanted: BTreeMap<ResourceName, Role> = BTreeMap::new();
    for e in &law.controllers {
        let c = &e.controller;
        wanted.entry(c.feedback.clone()).or_insert(Role::Feedback);
        if let Some(r) = &c.reference {
            wanted.entry(r.clone()).or_insert(Role::Reference);
        }
        wanted.entry(c.effector.clone()).or_insert(Role::Effector);
    }
    let mut set = ResourceSet::new();
    let mut bound = Vec::new();
    let mut maps: Vec<(ResourceName, ResourceName)> = Vec::new();
    for (name, role) in wanted {
        let address = Address::parse(&name)?;
        // A reference may be a sensor too (a triangulated position), and feedback a reference.
        let kinds: &[ServiceKind] = match role {
            Role::Effector => &[ServiceKind::Effector],
            Role::Feedback => &[ServiceKind::Sensor, ServiceKind::Reference],
            Role::Reference => &[ServiceKind::Reference, ServiceKind::Sensor],
        };
        // A resource must answer within the bind timeout; a peer that has just connected may
        // need a few tries before its queries are routed.
        let deadline = tokio::time::Instant::now() + timeout;
        let mut found = None;
        'search: loop {
            for &k in kinds {
                let uri = address.uri(k);
                match tokio::time::timeout_at(deadline, node.call(&uri, Operation::Get)).await {
                    Ok(Ok(value)) => {
                        found = Some((k, uri, value));
                        break 'search;
                    }
                    Ok(Err(NodeError::NotFound(_))) => continue,
                    Err(_) => break 'search,
                    Ok(Err(e)) => return Err(e.into()),
                }
            }
            if tokio::time::Instant::now() >= deadline {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let Some((k, uri, value)) = found else {
            let uri = address.uri(kinds[0]);
            let known = known(node, address.node().as_str(), kinds[0]).await;
            return Err(BindError::Unknown {
                name,
                kind: kinds[0],
                uri,
                known,
            });
        };
        let bad = |reason: String| BindError::Contract {
            uri: uri.clone(),
            kind: k,
            reason,
        };
        let ty: SignalType = match decode(role, value) {
            Read::Sensor(s) => {
                for effector in &s.maps {
                    let e = address.sibling(effector).map_err(|e| bad(e.to_string()))?;
                    maps.push((name.clone(), e.name().clone()));
                }
                s.ty
            }
            Read::Effector(e) => e.ty,
            Read::Broken(reason) => return Err(bad(reason)),
            Read::Lost => return Err(bad("no state".into())),
        };
        set.add(Resource::new(name.clone(), role, ty))
            .map_err(|e| bad(e.to_string()))?;
        bound.push(Bound { address, uri, role });
    }
    for (sensor, effector) in maps {
        if set.get(&effector).is_some() {
            set.declare_jacobian(&sensor, &effector)
                .expect("both resources are in the set");
        }
    }
    Ok((set, bound))
}

/// The names of the `kind` services on `node`, for an error message.
async fn known(node: &Node, on: &str, kind: ServiceKind) -> Vec<String> {
    let filter = cb_runtime::node::Filter {
        kind: Some(kind.to_string()),
        ..Default::default()
    };
    match node.lookup(&filter).await {
        Ok(infos) => infos
            .into_iter()
            .filter(|i| i.uri.node.as_str() == on)
            .filter_map(|i| Some(format!("{} ({})", Address::of(&i.uri).ok()?, i.ty)))
            .collect(),
        Err(_) => Vec::new(),
    }
}

/// Whether a law is quiescent: its superior controller converged and every other one converged
/// or without stimulus.
pub fn phase_of(state: &State) -> LawPhase {
    match state.0.first() {
        Some(Predicate::Absent) => LawPhase::Lost,
        Some(Predicate::Converged)
            if state
                .0
                .iter()
                .all(|p| matches!(p, Predicate::Converged | Predicate::Absent)) =>
        {
            LawPhase::Quiescent
        }
        _ => LawPhase::Running,
    }
}

enum Control {
    Set(
        ControlLaw,
        Option<tokio::sync::oneshot::Sender<Result<(), BindError>>>,
    ),
    Stop,
}

/// The law service: its status, and requests to swap or stop the law.
struct LawService {
    status: Arc<Mutex<LawStatus>>,
    control: mpsc::UnboundedSender<Control>,
}

impl Service for LawService {
    fn contract(&self) -> Contract {
        contract::of(contract::names::LAW)
    }
    fn type_name(&self) -> String {
        ServiceKind::Law.as_str().into()
    }
    fn get(&self) -> Value {
        let status = self.status.lock().unwrap_or_else(PoisonError::into_inner);
        serde_json::to_value(&*status).expect("statuses serialize")
    }
    /// Queues a new law; it is bound before the next cycle, and a law that does not bind leaves
    /// the old one running with the reason in the status's `error`.
    fn replace(&mut self, state: Value) -> Result<(), ServiceError> {
        let set: SetLaw = serde_json::from_value(state).map_err(|e| {
            ServiceError::invalid_state(format!(
                "a law service takes {{\"law\": <law JSON or text>}}: {e}"
            ))
        })?;
        let law = match set.law {
            LawSource::Json(law) => law,
            LawSource::Text(text) => syntax::parse(&text).map_err(ServiceError::invalid_state)?,
        };
        self.control
            .send(Control::Set(law, None))
            .map_err(|_| ServiceError::invalid_state(SetLawError::Stopped))
    }
    fn update(&mut self, patch: Value) -> Result<(), ServiceError> {
        self.replace(patch)
    }
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        let _ = self.control.send(Control::Stop);
        Ok(())
    }
}

struct ControllerService(Arc<Mutex<ControllerStatus>>);

impl Service for ControllerService {
    fn contract(&self) -> Contract {
        contract::of(contract::names::CONTROLLER)
    }
    fn type_name(&self) -> String {
        let s = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        s.report.controller.potential.name().to_string()
    }
    fn get(&self) -> Value {
        let s = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        serde_json::to_value(&*s).expect("statuses serialize")
    }
    fn replace(&mut self, _: Value) -> Result<(), ServiceError> {
        Err(ServiceError::invalid_state(
            "a controller's status is read-only; replace its law's instead",
        ))
    }
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        Err(ServiceError::forbidden(
            "a controller belongs to its law: drop the law instead",
        ))
    }
}

/// A running law (see the module documentation). Dropping the handle stops it.
#[derive(Debug)]
pub struct Law {
    uri: Uri,
    status: Arc<Mutex<LawStatus>>,
    control: mpsc::UnboundedSender<Control>,
    updates: tokio::sync::watch::Receiver<LawStatus>,
    task: tokio::task::JoinHandle<()>,
}

impl Law {
    /// Binds `law` and starts cycling it as `cb/<node>/law/<name>`.
    pub async fn start(
        node: Arc<Node>,
        name: &str,
        law: ControlLaw,
        config: LawConfig,
    ) -> Result<Self, BindError> {
        let runner = LawRunner::bind(Arc::clone(&node), law, config).await?;
        let status = Arc::new(Mutex::new(initial_status(&runner)));
        let (control, rx) = mpsc::unbounded_channel();
        let service = LawService {
            status: Arc::clone(&status),
            control: control.clone(),
        };
        let handle = node
            .serve_async(ServiceKind::Law.as_str(), name, service)
            .await?;
        let uri = handle.uri().clone();
        let (tx, updates) = tokio::sync::watch::channel(initial_status(&runner));
        let supervisor = Supervisor {
            node: Arc::clone(&node),
            name: name.to_string(),
            runner,
            status: Arc::clone(&status),
            handle,
            controllers: Vec::new(),
            updates: tx,
        };
        let task = node.spawn(supervisor.run(rx, config.period));
        Ok(Self {
            uri,
            status,
            control,
            updates,
            task,
        })
    }

    pub fn uri(&self) -> &Uri {
        &self.uri
    }

    pub fn status(&self) -> LawStatus {
        self.status
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Waits for the next published status (`None` once the law has ended).
    pub async fn next_status(&mut self) -> Option<LawStatus> {
        self.updates.changed().await.ok()?;
        Some(self.updates.borrow_and_update().clone())
    }

    /// Swaps the running law between two cycles; a law that does not bind leaves the old one
    /// running.
    pub async fn set_law(&self, law: ControlLaw) -> Result<(), SetLawError> {
        let (tx, rx) = tokio::sync::oneshot::channel();
        self.control
            .send(Control::Set(law, Some(tx)))
            .map_err(|_| SetLawError::Stopped)?;
        Ok(rx.await.map_err(|_| SetLawError::Stopped)??)
    }

    /// Stops the law: its effectors are told to hold where they are, its services withdrawn.
    pub async fn stop(self) {
        let _ = self.control.send(Control::Stop);
        let mut updates = self.updates.clone();
        while updates.changed().await.is_ok() {}
    }

    /// Whether the supervisor has ended (stopped or failed).
    pub fn is_finished(&self) -> bool {
        self.task.is_finished()
    }
}

impl Drop for Law {
    fn drop(&mut self) {
        let _ = self.control.send(Control::Stop);
    }
}

fn initial_status(runner: &LawRunner) -> LawStatus {
    let n = runner.law().controllers.len();
    LawStatus {
        law: runner.law().clone(),
        text: syntax::print(runner.law()),
        phase: LawPhase::Starting,
        cycle: 0,
        time: 0.0,
        state: State(vec![Predicate::Unknown; n]),
        controllers: Vec::new(),
        restarts: vec![0; n],
        removed: Vec::new(),
        error: None,
    }
}

struct Supervisor {
    node: Arc<Node>,
    name: String,
    runner: LawRunner,
    status: Arc<Mutex<LawStatus>>,
    handle: ServiceHandle,
    controllers: Vec<(Arc<Mutex<ControllerStatus>>, ServiceHandle)>,
    updates: tokio::sync::watch::Sender<LawStatus>,
}

impl Supervisor {
    async fn run(mut self, mut control: mpsc::UnboundedReceiver<Control>, period: Duration) {
        let mut ticks = tokio::time::interval(period);
        ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        // A refused swap is reported until a later swap succeeds; a cycle's problem until the
        // next clean cycle.
        let mut swap_error: Option<String> = None;
        let mut cycle_error: Option<String> = None;
        loop {
            tokio::select! {
                _ = ticks.tick() => {}
                msg = control.recv() => match msg {
                    None | Some(Control::Stop) => break,
                    Some(Control::Set(law, reply)) => {
                        let result = self.runner.rebind(law).await;
                        swap_error = result.as_ref().err().map(ToString::to_string);
                        if result.is_ok() {
                            self.starting_over();
                        }
                        if let Some(reply) = reply {
                            let _ = reply.send(result);
                        }
                        let error = swap_error.clone().or_else(|| cycle_error.clone());
                        self.publish(None, error, self.runner.is_failed()).await;
                        continue;
                    }
                },
            }
            let phase = match self.runner.cycle().await {
                Cycle::Stepped(step) => {
                    cycle_error = None;
                    self.publish_controllers(&step).await;
                    Some((phase_of(&step.state), step))
                }
                Cycle::Idle => None,
                Cycle::Failed { error: e, .. } => {
                    cycle_error = Some(e);
                    None
                }
            };
            let error = swap_error.clone().or_else(|| cycle_error.clone());
            let failed = self.runner.is_failed();
            self.publish(phase, error, failed).await;
            if failed {
                break;
            }
        }
        self.runner.hold().await;
        let final_phase = if self.status().phase == LawPhase::Failed {
            LawPhase::Failed
        } else {
            LawPhase::Stopped
        };
        self.set_phase(final_phase).await;
    }

    /// After a swap that bound: the status describes the new law, not yet cycled (`starting`,
    /// every predicate `X`, no controller reports), so no status shows one law's text with
    /// another's controllers.
    fn starting_over(&self) {
        let mut s = self.status.lock().unwrap_or_else(PoisonError::into_inner);
        s.phase = LawPhase::Starting;
        s.state = State(vec![
            Predicate::Unknown;
            self.runner.law().controllers.len()
        ]);
        s.controllers.clear();
    }

    fn status(&self) -> LawStatus {
        self.status
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    async fn set_phase(&self, phase: LawPhase) {
        let status = {
            let mut s = self.status.lock().unwrap_or_else(PoisonError::into_inner);
            s.phase = phase;
            s.clone()
        };
        self.handle
            .notify(serde_json::to_value(&status).expect("statuses serialize"))
            .await;
        let _ = self.updates.send(status);
    }

    async fn publish(
        &self,
        stepped: Option<(LawPhase, Step)>,
        error: Option<String>,
        failed: bool,
    ) {
        let status = {
            let mut s = self.status.lock().unwrap_or_else(PoisonError::into_inner);
            let law = self.runner.law();
            s.law = law.clone();
            s.text = syntax::print(law);
            s.cycle = self.runner.cycles();
            s.time = self.runner.time().unwrap_or(s.time);
            s.restarts = self.runner.restarts().to_vec();
            s.removed = self.runner.removed().to_vec();
            s.error = error;
            if let Some((phase, step)) = stepped {
                s.phase = phase;
                s.state = step.state.clone();
                s.controllers = step.controllers;
            }
            if failed {
                s.phase = LawPhase::Failed;
            }
            s.clone()
        };
        self.handle
            .notify(serde_json::to_value(&status).expect("statuses serialize"))
            .await;
        let _ = self.updates.send(status);
    }

    /// Keeps one controller service per controller, in priority order.
    async fn publish_controllers(&mut self, step: &Step) {
        let law_uri = self.handle.uri().to_string();
        let same = self.controllers.len() == step.controllers.len()
            && self
                .controllers
                .iter()
                .zip(&step.controllers)
                .all(|((s, _), r)| {
                    s.lock()
                        .unwrap_or_else(PoisonError::into_inner)
                        .report
                        .controller
                        == r.controller
                });
        if !same {
            self.controllers.clear();
            for (priority, report) in step.controllers.iter().enumerate() {
                let status = Arc::new(Mutex::new(ControllerStatus {
                    law: law_uri.clone(),
                    priority,
                    report: report.clone(),
                }));
                let name = format!("{}.{priority}", self.name);
                match self
                    .node
                    .serve_async(
                        ServiceKind::Controller.as_str(),
                        &name,
                        ControllerService(Arc::clone(&status)),
                    )
                    .await
                {
                    Ok(handle) => self.controllers.push((status, handle)),
                    Err(e) => tracing::warn!("cannot serve controller {name}: {e}"),
                }
            }
        }
        for ((status, handle), report) in self.controllers.iter().zip(&step.controllers) {
            let value = {
                let mut s = status.lock().unwrap_or_else(PoisonError::into_inner);
                s.report = report.clone();
                serde_json::to_value(&*s).expect("statuses serialize")
            };
            handle.notify(value).await;
        }
    }
}
