//! The law as a supervisor actor on its node: the law and controller services, status each
//! cycle, live law changes, one-for-one restarts, a clean stop.
//!
//! [`LawActor`] is an actix actor on the node's arbiter, beside its controllers' actors (so a
//! cycle's messages stay on one thread). Its turns are exclusive: a cycle, a swap of the law or
//! the stop runs with every other message held until it is done; between turns it waits for its
//! robots' next frame (or its period, for a law that reads no frames) while it goes on taking
//! messages, so a swap or a stop never waits for a frame.

use std::future::Future;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use actix::fut::{ActorFutureExt, WrapFuture};
use actix::{Actor, ActorContext, Addr, AsyncContext, Context, Handler, SpawnHandle};
use cb_runtime::node::{Node, Service, ServiceError, ServiceHandle};
use cb_runtime::wire::{Contract, Uri};
use cb_services::{ControlLaw, Predicate, State, Step};
use serde_json::Value;

use super::{BindError, Cycle, LawConfig, LawRunner, SetLawError, phase_of};
use crate::contract::{
    self, ControllerStatus, LawPhase, LawSource, LawStatus, ServiceKind, SetLaw,
};
use crate::syntax;

/// Swap the running law between two cycles (bound first; one that does not bind leaves the old
/// law running), answering on `reply` if given.
#[derive(actix::Message)]
#[rtype(result = "()")]
struct Swap {
    law: ControlLaw,
    reply: Option<tokio::sync::oneshot::Sender<Result<(), BindError>>>,
}

/// Stop the law: its effectors hold, its services are withdrawn, the actor ends.
#[derive(actix::Message)]
#[rtype(result = "()")]
struct Stop;

/// The law service: its status, and requests to swap or stop the law.
struct LawService {
    status: Arc<Mutex<LawStatus>>,
    supervisor: Addr<LawActor>,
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
        if !self.supervisor.connected() {
            return Err(ServiceError::invalid_state(SetLawError::Stopped));
        }
        self.supervisor.do_send(Swap { law, reply: None });
        Ok(())
    }
    fn update(&mut self, patch: Value) -> Result<(), ServiceError> {
        self.replace(patch)
    }
    /// Stops the law (its effectors hold); never refused.
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        self.supervisor.do_send(Stop);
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
    supervisor: Addr<LawActor>,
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
        let (tx, updates) = tokio::sync::watch::channel(initial_status(&runner));
        // The actor's mailbox first: its address is the law service's way to it, and the
        // actor needs the service's handle. Messages sent before it runs wait in the mailbox.
        let (mailbox, inbox) = actix::dev::channel::channel(16);
        let supervisor = Addr::new(mailbox);
        let service = LawService {
            status: Arc::clone(&status),
            supervisor: supervisor.clone(),
        };
        let handle = node
            .serve_as_actor_async(ServiceKind::Law.as_str(), name, service)
            .await?;
        let uri = handle.uri().clone();
        let actor = LawActor {
            core: Some(Core {
                node: Arc::clone(&node),
                name: name.to_string(),
                runner,
                status: Arc::clone(&status),
                handle,
                controllers: Vec::new(),
                updates: tx,
                swap_error: None,
                cycle_error: None,
            }),
            waiting: None,
            period: config.period,
            next_tick: Instant::now(),
        };
        let started = node.arbiter().spawn_fn(move || {
            let context = Context::with_receiver(inbox);
            actix::spawn(context.into_future(actor));
        });
        if !started {
            return Err(BindError::Node(cb_runtime::node::NodeError::Closed));
        }
        Ok(Self {
            uri,
            status,
            supervisor,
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
        let (reply, answer) = tokio::sync::oneshot::channel();
        self.supervisor.do_send(Swap {
            law,
            reply: Some(reply),
        });
        // An actor that has ended drops the message, and with it the reply.
        Ok(answer.await.map_err(|_| SetLawError::Stopped)??)
    }

    /// Stops the law: its effectors are told to hold where they are, its services withdrawn.
    pub async fn stop(self) {
        self.supervisor.do_send(Stop);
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
        self.supervisor.do_send(Stop);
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

/// What the supervisor actor works on; taken out of the actor for each exclusive turn.
struct Core {
    node: Arc<Node>,
    name: String,
    runner: LawRunner,
    status: Arc<Mutex<LawStatus>>,
    handle: ServiceHandle,
    controllers: Vec<(Arc<Mutex<ControllerStatus>>, ServiceHandle)>,
    updates: tokio::sync::watch::Sender<LawStatus>,
    /// A refused swap, reported until a later swap binds.
    swap_error: Option<String>,
    /// A cycle's problem, reported until the next clean cycle.
    cycle_error: Option<String>,
}

/// The law's supervisor (see the module documentation).
pub(super) struct LawActor {
    /// `None` only during a turn (when no message is taken).
    core: Option<Core>,
    /// The wait for the next cycle, cancelled by a swap or a stop.
    waiting: Option<SpawnHandle>,
    period: Duration,
    /// When a law that reads no frames cycles next.
    next_tick: Instant,
}

impl Actor for LawActor {
    type Context = Context<Self>;

    fn started(&mut self, ctx: &mut Context<Self>) {
        self.await_turn(ctx);
    }
}

impl Handler<Swap> for LawActor {
    type Result = ();

    fn handle(&mut self, msg: Swap, ctx: &mut Context<Self>) {
        self.exclusive(ctx, move |mut core| async move {
            core.swap(msg.law, msg.reply).await;
            (core, true)
        });
    }
}

impl Handler<Stop> for LawActor {
    type Result = ();

    fn handle(&mut self, _: Stop, ctx: &mut Context<Self>) {
        self.exclusive(ctx, |mut core| async move {
            core.finish().await;
            (core, false)
        });
    }
}

impl LawActor {
    /// Waits, without holding messages back, for the next cycle: a frame of the law's robots
    /// (or the staleness limit, to read them lost) for a law that reads frames, its period
    /// otherwise.
    fn await_turn(&mut self, ctx: &mut Context<Self>) {
        let Some(core) = &self.core else { return };
        let stale_after = core.runner.config().stale_after;
        let due: std::pin::Pin<Box<dyn Future<Output = ()>>> = if core.runner.has_frames() {
            let frame = core.runner.wait_frame(stale_after);
            Box::pin(async move {
                frame.await;
            })
        } else {
            Box::pin(tokio::time::sleep_until(self.next_tick.into()))
        };
        let turn = due.into_actor(self).map(|(), act: &mut Self, ctx| {
            act.waiting = None;
            act.next_tick = Instant::now() + act.period;
            act.exclusive(ctx, |mut core| async move {
                let go_on = core.turn().await;
                (core, go_on)
            });
        });
        self.waiting = Some(ctx.spawn(turn));
    }

    /// Runs `work` on the core with every other message held until it is done, then waits for
    /// the next turn if it says to go on, or ends the actor.
    fn exclusive<W, F>(&mut self, ctx: &mut Context<Self>, work: W)
    where
        W: FnOnce(Core) -> F,
        F: Future<Output = (Core, bool)> + 'static,
    {
        if let Some(waiting) = self.waiting.take() {
            ctx.cancel_future(waiting);
        }
        // Already ended (a second stop): nothing to do.
        let Some(core) = self.core.take() else { return };
        let done = work(core)
            .into_actor(self)
            .map(|(core, go_on), act: &mut Self, ctx| {
                act.core = Some(core);
                if go_on {
                    act.await_turn(ctx);
                } else {
                    act.waiting = None;
                    ctx.stop();
                }
            });
        ctx.wait(done);
    }
}

impl Core {
    /// One cycle, its status published; `false` once the law has failed (its effectors then
    /// hold and its status says so).
    async fn turn(&mut self) -> bool {
        let phase = match self.runner.cycle().await {
            Cycle::Stepped(step) => {
                self.cycle_error = None;
                self.publish_controllers(&step).await;
                Some((phase_of(&step.state), step))
            }
            Cycle::Idle => None,
            Cycle::Failed { error: e, .. } => {
                self.cycle_error = Some(e);
                None
            }
        };
        let failed = self.runner.is_failed();
        self.publish(phase, self.error(), failed).await;
        if failed {
            self.finish().await;
        }
        !failed
    }

    /// Binds `law` in place of the running one; one that does not bind leaves the old law
    /// running, with the reason in the status's `error`.
    async fn swap(
        &mut self,
        law: ControlLaw,
        reply: Option<tokio::sync::oneshot::Sender<Result<(), BindError>>>,
    ) {
        let result = self.runner.rebind(law).await;
        self.swap_error = result.as_ref().err().map(ToString::to_string);
        if result.is_ok() {
            self.starting_over();
        }
        if let Some(reply) = reply {
            let _ = reply.send(result);
        }
        self.publish(None, self.error(), self.runner.is_failed())
            .await;
    }

    /// The effectors told to hold, the final phase published.
    async fn finish(&mut self) {
        self.runner.hold().await;
        let final_phase = if self.status().phase == LawPhase::Failed {
            LawPhase::Failed
        } else {
            LawPhase::Stopped
        };
        self.set_phase(final_phase).await;
    }

    fn error(&self) -> Option<String> {
        self.swap_error.clone().or_else(|| self.cycle_error.clone())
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
