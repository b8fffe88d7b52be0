//! The law manager: a service through which any client (another process, another language)
//! starts and stops laws on this node.
//!
//! `cb/<node>/manager/laws`, contract `cb.law_manager`:
//! - `get` → [`ManagerState`]: the laws it runs (URI, text, phase, state, error), the laws that
//!   ended by themselves (failed, or dropped at their own URI) with their last status — at most
//!   [`ENDED`], until their name starts again or is stopped —, the last bind error of each name
//!   that failed, and the references it serves for clients;
//! - `update` or `replace` with [`ManagerRequest`]: `{"start": {"name": "...", "law": <text or
//!   JSON>}}`, `{"stop": "<name>"}`, `{"reference": {"name": "...", "type": <signal type>,
//!   "value": [...] or null}}` (a settable reference `cb/<node>/reference/<name>`) or
//!   `{"remove_reference": "<name>"}`. A request that does not parse, a name that is not a URI
//!   segment, or a value that does not fit its type is refused at once (`invalid_state`);
//!   binding and serving run after the reply, and their outcome shows in `get` (and, for a law
//!   that binds, as its own service `cb/<node>/law/<name>`).
//! - `drop` is refused (`forbidden`): the manager belongs to its node.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use cb_runtime::node::{Node, NodeError, Service, ServiceError, ServiceHandle};
use cb_runtime::wire::{Contract, Segment};
use cb_services::{ControlLaw, Signal, SignalType, State};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use tokio::sync::mpsc;

use crate::contract::{self, LawPhase, LawSource, ServiceKind};
use crate::law::{Law, LawConfig};
use crate::robot::ReferenceService;
use crate::syntax;

/// How many laws that ended by themselves the manager keeps listed (the oldest go first).
pub const ENDED: usize = 32;

/// A request to the manager.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ManagerRequest {
    Start {
        name: String,
        law: LawSource,
    },
    Stop(String),
    /// Serve a settable reference on the manager's node.
    Reference {
        name: String,
        #[serde(rename = "type")]
        ty: SignalType,
        value: Option<Vec<f64>>,
    },
    RemoveReference(String),
}

/// One law the manager runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ManagedLaw {
    pub uri: String,
    pub text: String,
    pub phase: LawPhase,
    pub state: State,
    /// The law's last error (why it failed, for a law that ended so).
    #[serde(default)]
    pub error: Option<String>,
}

/// The manager's state.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ManagerState {
    pub laws: BTreeMap<String, ManagedLaw>,
    /// The last bind error of each name whose start failed (or reference that could not be
    /// served).
    pub errors: BTreeMap<String, String>,
    /// The references served for clients, by name: their URIs.
    #[serde(default)]
    pub references: BTreeMap<String, String>,
}

enum Op {
    Start(String, ControlLaw),
    Stop(String),
    Reference(String, ReferenceService),
    RemoveReference(String),
}

struct ManagerService {
    state: Arc<Mutex<ManagerState>>,
    ops: mpsc::UnboundedSender<Op>,
}

impl Service for ManagerService {
    fn contract(&self) -> Contract {
        contract::of(contract::names::LAW_MANAGER)
    }
    fn type_name(&self) -> String {
        "law_manager".into()
    }
    fn get(&self) -> Value {
        let s = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        serde_json::to_value(&*s).expect("manager states serialize")
    }
    fn replace(&mut self, state: Value) -> Result<(), ServiceError> {
        let request: ManagerRequest = serde_json::from_value(state).map_err(|e| {
            ServiceError::invalid_state(format!("the manager takes {{\"start\": {{\"name\": ..., \"law\": ...}}}} or {{\"stop\": name}}: {e}"))
        })?;
        let op = match request {
            ManagerRequest::Reference { name, ty, value } => {
                Segment::new(&name).map_err(ServiceError::invalid_state)?;
                let value = value
                    .map(|v| Signal::new(ty.clone(), v))
                    .transpose()
                    .map_err(ServiceError::invalid_state)?;
                Op::Reference(name, ReferenceService::new(ty, value))
            }
            ManagerRequest::RemoveReference(name) => Op::RemoveReference(name),
            ManagerRequest::Start { name, law } => {
                Segment::new(&name).map_err(ServiceError::invalid_state)?;
                let law = match law {
                    LawSource::Json(law) => law,
                    LawSource::Text(text) => {
                        syntax::parse(&text).map_err(ServiceError::invalid_state)?
                    }
                };
                Op::Start(name, law)
            }
            ManagerRequest::Stop(name) => Op::Stop(name),
        };
        // Under the lock, so the manager's task does not write a listing made before this op
        // over its effect (see `run`).
        let mut state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        if let Op::Stop(name) = &op {
            state.laws.remove(name);
        }
        self.ops
            .send(op)
            .map_err(|_| ServiceError::invalid_state("the manager has stopped"))
    }
    fn update(&mut self, patch: Value) -> Result<(), ServiceError> {
        self.replace(patch)
    }
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        Err(ServiceError::forbidden(
            "the law manager belongs to its node: a client cannot drop it",
        ))
    }
}

/// A running manager; dropping it stops every law it started.
#[derive(Debug)]
pub struct LawManager {
    _service: ServiceHandle,
    task: tokio::task::JoinHandle<()>,
}

impl std::fmt::Debug for Op {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Start(name, _) => write!(f, "Start({name})"),
            Self::Stop(name) => write!(f, "Stop({name})"),
            Self::Reference(name, _) => write!(f, "Reference({name})"),
            Self::RemoveReference(name) => write!(f, "RemoveReference({name})"),
        }
    }
}

impl LawManager {
    /// Serves the manager on `node` (blocking until declared; call from synchronous code).
    pub fn serve(node: &Arc<Node>, config: LawConfig) -> Result<Self, NodeError> {
        let state = Arc::new(Mutex::new(ManagerState::default()));
        let (ops, rx) = mpsc::unbounded_channel();
        let service = node.serve(
            ServiceKind::Manager.as_str(),
            "laws",
            ManagerService {
                state: Arc::clone(&state),
                ops,
            },
        )?;
        let task = node.spawn(run(Arc::clone(node), rx, state, config));
        Ok(Self {
            _service: service,
            task,
        })
    }
}

impl Drop for LawManager {
    fn drop(&mut self) {
        // The service holds a sender too, so the channel stays open: abort the task. Its laws
        // are dropped with it, and each one's supervisor then stops and holds its effectors.
        self.task.abort();
    }
}

async fn run(
    node: Arc<Node>,
    mut ops: mpsc::UnboundedReceiver<Op>,
    state: Arc<Mutex<ManagerState>>,
    config: LawConfig,
) {
    let mut manager = Running {
        node,
        config,
        state,
        laws: BTreeMap::new(),
        ended: Vec::new(),
        references: BTreeMap::new(),
    };
    let mut ticks = tokio::time::interval(Duration::from_millis(100));
    loop {
        tokio::select! {
            op = ops.recv() => match op {
                None => break,
                Some(op) => manager.apply(op).await,
            },
            _ = ticks.tick() => {}
        }
        manager.retire_ended();
        // The service queues an op while it holds the state's lock, having already shown its
        // effect there (a stop's law is gone from the list at once): a listing made before such
        // an op is taken must not be written, or the stopped law would come back for a tick.
        let listing = manager.listing();
        let mut s = lock(&manager.state);
        if ops.is_empty() {
            (s.laws, s.references) = listing;
        }
    }
    for (_, law) in manager.laws {
        law.stop().await;
    }
}

/// The manager's task: what it runs and serves.
struct Running {
    node: Arc<Node>,
    config: LawConfig,
    state: Arc<Mutex<ManagerState>>,
    laws: BTreeMap<String, Law>,
    /// Laws that ended by themselves, oldest first, with their last status.
    ended: Vec<(String, ManagedLaw)>,
    references: BTreeMap<String, ServiceHandle>,
}

impl Running {
    async fn apply(&mut self, op: Op) {
        match op {
            Op::Start(name, law) => {
                if let Some(old) = self.laws.remove(&name) {
                    old.stop().await;
                }
                self.ended.retain(|(n, _)| *n != name);
                let started = Law::start(Arc::clone(&self.node), &name, law, self.config).await;
                if let Some(law) = self.outcome(&name, started) {
                    self.laws.insert(name, law);
                }
            }
            Op::Stop(name) => {
                if let Some(law) = self.laws.remove(&name) {
                    law.stop().await;
                }
                self.ended.retain(|(n, _)| *n != name);
            }
            Op::Reference(name, service) => {
                let kind = ServiceKind::Reference.as_str();
                let served = self.node.serve_as_actor_async(kind, &name, service).await;
                if let Some(handle) = self.outcome(&name, served) {
                    self.references.insert(name, handle);
                }
            }
            Op::RemoveReference(name) => {
                self.references.remove(&name);
            }
        }
    }

    /// Records how a start or a reference of `name` went in `errors`: a success clears the
    /// name's error, a failure sets it.
    fn outcome<T>(&self, name: &str, result: Result<T, impl std::fmt::Display>) -> Option<T> {
        let mut state = lock(&self.state);
        match result {
            Ok(value) => {
                state.errors.remove(name);
                Some(value)
            }
            Err(e) => {
                state.errors.insert(name.to_string(), e.to_string());
                None
            }
        }
    }

    /// Moves the laws that have ended by themselves to `ended` (at most [`ENDED`]).
    fn retire_ended(&mut self) {
        let finished: Vec<String> = self
            .laws
            .iter()
            .filter(|(_, l)| l.is_finished())
            .map(|(n, _)| n.clone())
            .collect();
        for name in finished {
            if let Some(law) = self.laws.remove(&name) {
                self.ended.retain(|(n, _)| *n != name);
                self.ended.push((name, managed(&law)));
                if self.ended.len() > ENDED {
                    self.ended.remove(0);
                }
            }
        }
    }

    /// The laws (running and ended) and the references, as the state lists them.
    fn listing(&self) -> (BTreeMap<String, ManagedLaw>, BTreeMap<String, String>) {
        let mut laws: BTreeMap<String, ManagedLaw> = self.ended.iter().cloned().collect();
        laws.extend(
            self.laws
                .iter()
                .map(|(name, law)| (name.clone(), managed(law))),
        );
        let references = self
            .references
            .iter()
            .map(|(name, h)| (name.clone(), h.uri().to_string()))
            .collect();
        (laws, references)
    }
}

/// What the manager lists of a law: its status now (its last, once it has ended).
fn managed(law: &Law) -> ManagedLaw {
    let s = law.status();
    ManagedLaw {
        uri: law.uri().to_string(),
        text: s.text,
        phase: s.phase,
        state: s.state,
        error: s.error,
    }
}

fn lock(state: &Mutex<ManagerState>) -> std::sync::MutexGuard<'_, ManagerState> {
    state.lock().unwrap_or_else(PoisonError::into_inner)
}
