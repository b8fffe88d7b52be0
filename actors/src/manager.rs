//! The law manager: a service through which any client (another process, another language)
//! starts and stops laws on this node.
//!
//! `cb/<node>/manager/laws`, contract `cb.law_manager`:
//! - `get` → [`ManagerState`]: the laws it runs (URI, text, phase, state) and the last bind error
//!   of each name that failed;
//! - `update` or `replace` with [`ManagerRequest`]: `{"start": {"name": "...", "law": <text or
//!   JSON>}}` or `{"stop": "<name>"}`. A request that does not parse, or a name that is not a URI
//!   segment, is refused at once (`invalid_state`); binding runs after the reply, and its
//!   outcome shows in `get` and, on success, as the law's own service `cb/<node>/law/<name>`.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use cb_runtime::node::{Node, NodeError, Service, ServiceError, ServiceHandle};
use cb_runtime::wire::{Contract, Segment};
use cb_services::{ControlLaw, State};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use tokio::sync::mpsc;

use crate::contract::{self, LawPhase, LawSource, ServiceKind};
use crate::law::{Law, LawConfig};
use crate::syntax;

/// A request to the manager.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ManagerRequest {
    Start { name: String, law: LawSource },
    Stop(String),
}

/// One law the manager runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ManagedLaw {
    pub uri: String,
    pub text: String,
    pub phase: LawPhase,
    pub state: State,
}

/// The manager's state.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ManagerState {
    pub laws: BTreeMap<String, ManagedLaw>,
    /// The last bind error of each name whose start failed.
    pub errors: BTreeMap<String, String>,
}

enum Op {
    Start(String, ControlLaw),
    Stop(String),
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
        self.ops
            .send(op)
            .map_err(|_| ServiceError::invalid_state("the manager has stopped"))
    }
    fn update(&mut self, patch: Value) -> Result<(), ServiceError> {
        self.replace(patch)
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
    let mut laws: BTreeMap<String, Law> = BTreeMap::new();
    let mut ticks = tokio::time::interval(Duration::from_millis(100));
    loop {
        tokio::select! {
            op = ops.recv() => match op {
                None => break,
                Some(Op::Start(name, law)) => {
                    if let Some(old) = laws.remove(&name) {
                        old.stop().await;
                    }
                    match Law::start(Arc::clone(&node), &name, law, config).await {
                        Ok(law) => {
                            lock(&state).errors.remove(&name);
                            laws.insert(name, law);
                        }
                        Err(e) => {
                            lock(&state).errors.insert(name, e.to_string());
                        }
                    }
                }
                Some(Op::Stop(name)) => {
                    if let Some(law) = laws.remove(&name) {
                        law.stop().await;
                    }
                }
            },
            _ = ticks.tick() => {}
        }
        laws.retain(|_, l| !l.is_finished());
        let managed = laws
            .iter()
            .map(|(name, law)| {
                let s = law.status();
                let entry = ManagedLaw {
                    uri: law.uri().to_string(),
                    text: s.text,
                    phase: s.phase,
                    state: s.state,
                };
                (name.clone(), entry)
            })
            .collect();
        lock(&state).laws = managed;
    }
    for (_, law) in laws {
        law.stop().await;
    }
}

fn lock(state: &Mutex<ManagerState>) -> std::sync::MutexGuard<'_, ManagerState> {
    state.lock().unwrap_or_else(PoisonError::into_inner)
}
