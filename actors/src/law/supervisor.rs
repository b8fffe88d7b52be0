//! The law as a supervisor task on its node: the law and controller services, status each
//! cycle, live law changes, one-for-one restarts, a clean stop.

use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use cb_runtime::node::{Node, Service, ServiceError, ServiceHandle};
use cb_runtime::wire::{Contract, Uri};
use cb_services::{ControlLaw, Predicate, State, Step};
use serde_json::Value;
use tokio::sync::mpsc;

use super::{BindError, Cycle, LawConfig, LawRunner, SetLawError, phase_of};
use crate::contract::{
    self, ControllerStatus, LawPhase, LawSource, LawStatus, ServiceKind, SetLaw,
};
use crate::syntax;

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
    /// Stops the law (its effectors hold); never refused.
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        let _ = self.control.send(Control::Stop);
        Ok(())
    }
    fn drop_ends(&self) -> bool {
        true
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
            .serve_as_actor_async(ServiceKind::Law.as_str(), name, service)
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
        // On the node's arbiter, beside its controllers' actors: a cycle's messages to them
        // stay on one thread.
        if !node.arbiter().spawn(supervisor.run(rx, config.period)) {
            return Err(BindError::Node(cb_runtime::node::NodeError::Closed));
        }
        Ok(Self {
            uri,
            status,
            control,
            updates,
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
        self.updates.has_changed().is_err()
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
        let stale_after = self.runner.config().stale_after;
        loop {
            // A law that reads a robot's frames steps on their arrival (and, when none comes
            // within the staleness limit, reads its resources as lost); any other on a timer.
            let framed = self.runner.has_frames();
            tokio::select! {
                _ = ticks.tick(), if !framed => {}
                _ = self.runner.wait_frame(stale_after), if framed => {}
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
            .notify(serde_json::to_value(&status).expect("statuses serialize"));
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
        // Encoded only for a client that watches (the law's own handle reads `updates`).
        if self.handle.is_watched().await {
            self.handle
                .notify(serde_json::to_value(&status).expect("statuses serialize"));
        }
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
                    .serve_as_actor_async(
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
            let watched = handle.is_watched().await;
            let value = {
                let mut s = status.lock().unwrap_or_else(PoisonError::into_inner);
                s.report = report.clone();
                watched.then(|| serde_json::to_value(&*s).expect("statuses serialize"))
            };
            if let Some(value) = value {
                handle.notify(value);
            }
        }
    }
}
