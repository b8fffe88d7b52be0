//! One law's control cycle against services: bind, gather, step, command, restart.

use std::collections::BTreeMap;
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::Poll;
use std::time::{Duration, Instant};

use actix::Addr;
use cb_runtime::ccr::Port;
use cb_runtime::node::{CommandSender, FrameStream, Node, Stamped, Subscription};
use cb_runtime::wire::{Operation, TraceContext, Uri};
use cb_services::control::{Contribution, StepError};
use cb_services::{
    BoundLaw, ControlLaw, ControllerSpec, ResourceName, ResourceSet, Role, State, Step,
};
use tokio::task::JoinSet;
use tracing::Instrument;

use super::controller::{self, ControllerActor, Evaluate, Failure};
use super::read::{Read, decode, effector_state, from_frame, take_framed, take_sensor};
use super::resolve::{Chains, Grids, regrid, resolve, robot_info};
use super::{BindError, Bound, LawConfig, Snapshot, Source};
use crate::contract::{Command, SensorState};
use crate::robot::RobotFrame;
use crate::syntax;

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

/// The frames of one robot the law uses.
#[derive(Debug)]
pub(super) struct Feed {
    /// The robot service.
    pub(super) uri: Uri,
    pub(super) stream: FrameStream<RobotFrame>,
    /// The sequence number of the frame the last cycle used.
    pub(super) used: Option<u64>,
    /// The robot's planning revision the law's grids are of (see
    /// [`crate::robot::Robot::planning_revision`]).
    pub(super) planning_revision: u64,
}

/// One law's control cycle against services (see the module documentation).
#[derive(Debug)]
pub struct LawRunner {
    node: Arc<Node>,
    config: LawConfig,
    bound: BoundLaw,
    /// One actor per controller, by priority (see `controller`).
    actors: Vec<Addr<ControllerActor>>,
    resources: Vec<Bound>,
    /// The chains the robots' effectors drive (for manipulability), shared by every cycle's
    /// snapshot.
    chains: Arc<Chains>,
    /// The planning grids of the robots' position sensors (for harmonic controllers with a
    /// goal), as the robots gave them when the law was bound.
    grids: Arc<Grids>,
    feeds: Vec<Feed>,
    /// Command senders of the effectors read from frames, by (qualified) name.
    senders: BTreeMap<ResourceName, CommandSender<Command>>,
    /// The trace of the frame the cycle being gathered steps on.
    frame_trace: Option<TraceContext>,
    set: ResourceSet,
    last_time: Option<f64>,
    cycle: u64,
    restarts: Vec<u32>,
    clean_cycles: u64,
    removed: Vec<String>,
    /// Every controller was removed by the restart limit.
    failed: bool,
    /// The watched references, by index in `resources`.
    watches: BTreeMap<usize, Watched>,
    /// By index in `resources`: the qualified names of the effectors its frames' Jacobians
    /// name locally, found once.
    siblings: Vec<BTreeMap<ResourceName, ResourceName>>,
}

/// A reference read from its state notifications (see [`Source::Watch`]).
#[derive(Debug)]
struct Watched {
    subscription: Subscription,
    /// Its latest state; `None` once a request for it failed (lost until it answers again).
    latest: Option<SensorState>,
    /// When its state was last requested.
    asked: Instant,
}

/// Subscribes to the state of every watched reference among `resources`, then requests it (so
/// no change between the request and the subscription is missed).
async fn watch(node: &Node, resources: &[Bound], timeout: Duration) -> BTreeMap<usize, Watched> {
    let mut out = BTreeMap::new();
    for (i, b) in resources.iter().enumerate() {
        if b.source != Source::Watch {
            continue;
        }
        let Ok(subscription) = node.subscribe(&b.uri).await else {
            tracing::debug!(uri = %b.uri, "cannot watch; read as lost until it answers");
            continue;
        };
        let latest = ask(node, &b.uri, b.role, timeout).await;
        out.insert(
            i,
            Watched {
                subscription,
                latest,
                asked: Instant::now(),
            },
        );
    }
    out
}

/// A reference's state by request; `None` if it does not answer with one.
async fn ask(node: &Node, uri: &Uri, role: Role, timeout: Duration) -> Option<SensorState> {
    match tokio::time::timeout(timeout, node.call(uri, Operation::Get)).await {
        Ok(Ok(value)) => match decode(role, value) {
            Read::Sensor(s) => Some(s),
            _ => None,
        },
        _ => None,
    }
}

impl LawRunner {
    /// Resolves the law's resources and type-checks it.
    pub async fn bind(
        node: Arc<Node>,
        law: ControlLaw,
        config: LawConfig,
    ) -> Result<Self, BindError> {
        let mut feeds = Vec::new();
        let (set, resources, models) =
            resolve(&node, &law, config.bind_timeout, &mut feeds).await?;
        let n = law.controllers.len();
        let bound = BoundLaw::bind(law, &set)?;
        let senders = senders(&node, &resources);
        let actors = controller::start(&node, bound.controllers());
        let watches = watch(&node, &resources, config.call_timeout).await;
        Ok(Self {
            node,
            config,
            bound,
            actors,
            feeds,
            senders,
            frame_trace: None,
            set,
            last_time: None,
            cycle: 0,
            restarts: vec![0; n],
            clean_cycles: 0,
            removed: Vec::new(),
            failed: false,
            watches,
            siblings: vec![BTreeMap::new(); resources.len()],
            resources,
            chains: Arc::new(models.chains),
            grids: Arc::new(models.grids),
        })
    }

    pub fn law(&self) -> &ControlLaw {
        self.bound.law()
    }

    pub fn config(&self) -> &LawConfig {
        &self.config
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
        let mut feeds = std::mem::take(&mut self.feeds);
        let resolved = resolve(&self.node, &law, self.config.bind_timeout, &mut feeds).await;
        // Resolving only adds robots, so the old resources' indices hold either way.
        self.feeds = feeds;
        let (set, resources, models) = resolved?;
        let old: Vec<ControllerSpec> = self.specs();
        self.bound.rebind(law, &set)?;
        // Every controller starts afresh (a restart is a new actor); the law keeps the `phidot`
        // history of those that stay.
        self.actors = controller::start(&self.node, self.bound.controllers());
        self.restarts = self
            .specs()
            .iter()
            .map(|s| {
                old.iter()
                    .position(|o| o == s)
                    .map_or(0, |i| self.restarts[i])
            })
            .collect();
        self.senders = senders(&self.node, &resources);
        self.watches = watch(&self.node, &resources, self.config.call_timeout).await;
        self.set = set;
        self.siblings = vec![BTreeMap::new(); resources.len()];
        self.resources = resources;
        self.chains = Arc::new(models.chains);
        self.grids = Arc::new(models.grids);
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

    /// Frames of the law's robots that arrived while it was busy and were never used (the law
    /// was slower than its robots).
    pub fn skipped_frames(&self) -> u64 {
        self.feeds.iter().map(|f| f.stream.skipped()).sum()
    }

    /// Whether the law reads any robot's frames (it then cycles on their arrival).
    pub fn has_frames(&self) -> bool {
        !self.feeds.is_empty()
    }

    /// Waits until one of the law's robots has a frame the last cycle did not use, or `within`
    /// has passed; gives whether there is one, at once if there already is. The future borrows
    /// nothing, so the law's actor goes on taking messages while it waits.
    pub fn wait_frame(
        &self,
        within: Option<Duration>,
    ) -> impl Future<Output = bool> + Send + 'static {
        let fresh = |f: &Feed| f.stream.peek().is_some_and(|seq| Some(seq) != f.used);
        let ready = self.feeds.iter().any(fresh);
        // A stream that closes while waited on is not polled again (it has ended).
        let mut arrivals: Vec<Option<Pin<Box<dyn Future<Output = bool> + Send>>>> = self
            .feeds
            .iter()
            .filter(|f| !ready && !f.stream.is_closed())
            .map(|f| Some(Box::pin(f.stream.arrival()) as _))
            .collect();
        let any = std::future::poll_fn(move |cx| {
            if ready {
                return Poll::Ready(true);
            }
            for slot in &mut arrivals {
                let Some(a) = slot else { continue };
                match a.as_mut().poll(cx) {
                    Poll::Ready(true) => return Poll::Ready(true),
                    Poll::Ready(false) => *slot = None,
                    Poll::Pending => {}
                }
            }
            Poll::Pending
        });
        async move {
            match within {
                Some(limit) => tokio::time::timeout(limit, any).await.unwrap_or(false),
                None => any.await,
            }
        }
    }

    /// Fetches the planning grids of feed `k`'s robot again, its frames having said they
    /// changed (to `revision`): the robot's other grids are replaced by the ones its service
    /// gives now. If it does not answer in time, the law keeps the grids it has until they
    /// change again (a cycle is not held up by asking on every frame).
    async fn fetch_grids(&mut self, k: usize, revision: u64) {
        let uri = self.feeds[k].uri.clone();
        self.feeds[k].planning_revision = revision;
        let reply = tokio::time::timeout(self.config.call_timeout, robot_info(&self.node, &uri));
        let info = match reply.await {
            Ok(Ok(info)) => info,
            Ok(Err(e)) => {
                tracing::warn!(%uri, "its planning grids changed but cannot be fetched: {e}");
                return;
            }
            Err(_) => {
                tracing::warn!(%uri, "its planning grids changed but it gave none in time");
                return;
            }
        };
        self.feeds[k].planning_revision = info.planning_revision;
        self.grids = Arc::new(regrid(&self.grids, uri.node.as_str(), &info.planning));
        tracing::debug!(%uri, revision = info.planning_revision, "planning grids fetched again");
    }

    /// Reads every resource: each robot's latest frame (if not stale), and every other resource
    /// by a request, all at once, each under the call timeout.
    async fn gather(&mut self) -> Vec<Read> {
        let stale_after = self.config.stale_after;
        let frames: Vec<Option<Stamped<RobotFrame>>> = self
            .feeds
            .iter_mut()
            .map(|f| {
                let latest = f.stream.latest()?;
                f.used = Some(latest.seq);
                let stale = stale_after.is_some_and(|limit| latest.at.elapsed() > limit);
                (!stale).then_some(latest)
            })
            .collect();
        self.frame_trace = frames.iter().flatten().map(|f| f.trace).next();
        let frames: Vec<Option<Arc<RobotFrame>>> =
            frames.into_iter().map(|f| f.map(|f| f.frame)).collect();
        for (k, frame) in frames.iter().enumerate() {
            if let Some(f) = frame
                && f.planning_revision != self.feeds[k].planning_revision
            {
                self.fetch_grids(k, f.planning_revision).await;
            }
        }
        // A watched reference is asked again once its answer is older than the staleness
        // limit (never in lockstep: its notifications say everything).
        let due = |w: &Watched| stale_after.is_some_and(|limit| w.asked.elapsed() > limit);
        // Made only when something is asked (a law that reads frames only asks nothing).
        let mut set: Option<JoinSet<(usize, Read)>> = None;
        for (i, b) in self.resources.iter().enumerate() {
            let asked = match b.source {
                Source::Poll => true,
                Source::Watch => self.watches.get(&i).is_none_or(due),
                Source::Frame { .. } => false,
            };
            if !asked {
                continue;
            }
            if let Some(w) = self.watches.get(&i) {
                // What came before the request is no newer than its answer.
                while w.subscription.try_next().is_some() {}
            }
            let node = Arc::clone(&self.node);
            let (uri, role, timeout) = (b.uri.clone(), b.role, self.config.call_timeout);
            set.get_or_insert_with(JoinSet::new).spawn(async move {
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
        while let Some(done) = match set.as_mut() {
            Some(set) => set.join_next().await,
            None => None,
        } {
            if let Ok((i, read)) = done {
                if let Some(w) = self.watches.get_mut(&i) {
                    w.asked = Instant::now();
                    w.latest = match &read {
                        Read::Sensor(s) => Some(s.clone()),
                        _ => None,
                    };
                }
                reads[i] = Some(read);
            }
        }
        for (&i, w) in &mut self.watches {
            let mut changed = None;
            while let Some(n) = w.subscription.try_next() {
                changed = Some(n.state);
            }
            if let Some(state) = changed {
                w.latest = match decode(Role::Reference, state) {
                    Read::Sensor(s) => Some(s),
                    _ => None,
                };
            }
            if reads[i].is_none() {
                reads[i] = Some(w.latest.clone().map_or(Read::Lost, Read::Sensor));
            }
        }
        for (b, read) in self.resources.iter().zip(&mut reads) {
            if let Source::Frame { robot, local } = &b.source {
                *read = frames[*robot]
                    .as_ref()
                    .map(|f| from_frame(f, local, b.role));
            }
        }
        reads.into_iter().map(|r| r.unwrap_or(Read::Lost)).collect()
    }

    /// Runs one cycle: gather, step, command. Failures are the cycle's outcome
    /// ([`Cycle::Failed`]), handled by the restart strategy, not errors of the call.
    pub async fn cycle(&mut self) -> Cycle {
        let reads = self.gather().await;
        // One cycle is one trace with the frame it steps on (begun in the robot's process).
        let trace = self
            .frame_trace
            .take()
            .unwrap_or_else(TraceContext::new_root);
        let span =
            tracing::info_span!("cb.cycle", cycle = self.cycle, trace_id = %trace.trace_hex());
        self.step_on(reads, trace).instrument(span).await
    }

    async fn step_on(&mut self, reads: Vec<Read>, trace: TraceContext) -> Cycle {
        let mut snapshot = Snapshot {
            chains: Arc::clone(&self.chains),
            occupancy: Arc::clone(&self.grids),
            ..Snapshot::default()
        };
        let mut time: Option<f64> = None;
        let mut broken: Vec<(ResourceName, String)> = Vec::new();
        for (i, read) in reads.into_iter().enumerate() {
            let b = &self.resources[i];
            match read {
                Read::Framed(frame) => {
                    time = Some(time.map_or(frame.time, |t: f64| t.max(frame.time)));
                    let siblings = &mut self.siblings[i];
                    if let Err(reason) = take_framed(b, &frame, siblings, &mut snapshot) {
                        broken.push((b.name().clone(), reason));
                    }
                }
                Read::Sensor(s) => {
                    if let Some(st) = s.time {
                        time = Some(time.map_or(st, |t: f64| t.max(st)));
                    }
                    if let Err(reason) = take_sensor(b, s, &mut snapshot) {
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
        let snapshot = Arc::new(snapshot);
        let contributions = match self.evaluate(&snapshot, trace).await {
            Ok(c) => c,
            Err(failed) => return failed,
        };
        let composed = {
            let _span = tracing::info_span!("cb.compose", trace_id = %trace.trace_hex()).entered();
            self.bound.compose(contributions, &*snapshot, dt)
        };
        let step = match composed {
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
        self.command(&step, trace).await;
        Cycle::Stepped(step)
    }

    /// Sends the snapshot to every controller actor and takes all their contributions at once
    /// (a CCR join on one port), by priority; a controller that fails, or none answering within
    /// the call timeout, is the cycle's failure, handled one-for-one.
    async fn evaluate(
        &mut self,
        snapshot: &Arc<Snapshot>,
        trace: TraceContext,
    ) -> Result<Vec<Option<Contribution>>, Cycle> {
        let port = Port::new();
        for actor in &self.actors {
            actor.do_send(Evaluate {
                snapshot: Arc::clone(snapshot),
                reply: port.clone(),
                trace,
            });
        }
        let n = self.actors.len();
        let Ok(mut outcomes) = tokio::time::timeout(self.config.call_timeout, port.take_n(n)).await
        else {
            let error = "the controllers did not answer within the call timeout".to_string();
            return Err(self.fail_where(|_, _| true, error).await);
        };
        outcomes.sort_by_key(|(priority, _)| *priority);
        let mut contributions = Vec::with_capacity(n);
        for (priority, outcome) in outcomes {
            match outcome {
                Ok(c) => contributions.push(c),
                Err(Failure::Step(e)) => {
                    let name = match &e {
                        StepError::Plant { name, .. } => Some(name.clone()),
                        _ => None,
                    };
                    return Err(self.fail(name.as_ref(), e.to_string()).await);
                }
                Err(Failure::Panicked(why)) => {
                    let error = format!("the controller panicked: {why}");
                    return Err(self.fail_where(|i, _| i == priority, error).await);
                }
            }
        }
        Ok(contributions)
    }

    /// Sends each effector its command, all at once: a put on its command key for a robot
    /// that streams frames, an `update` otherwise. An effector that does not take it holds by
    /// its watchdog.
    async fn command(&self, step: &Step, trace: TraceContext) {
        // Made only for an effector commanded by a request.
        let mut set: Option<JoinSet<()>> = None;
        for cmd in &step.commands {
            let command = Command {
                command: cmd.position.clone(),
            };
            if let Some(sender) = self.senders.get(&cmd.effector) {
                if let Err(e) = sender.send_traced(command, trace.child()) {
                    tracing::debug!(uri = %sender.uri(), "command not sent: {e}");
                }
                continue;
            }
            let Some(b) = self.resources.iter().find(|b| b.name() == &cmd.effector) else {
                continue;
            };
            let node = Arc::clone(&self.node);
            let uri = b.uri.clone();
            let patch = serde_json::to_value(command).expect("commands serialize");
            let timeout = self.config.call_timeout;
            set.get_or_insert_with(JoinSet::new).spawn(async move {
                let op = Operation::Update { patch };
                let call = node.call_traced(&uri, op, trace.child());
                match tokio::time::timeout(timeout, call).await {
                    Ok(Ok(_)) => {}
                    Ok(Err(e)) => tracing::debug!(%uri, "command not taken: {e}"),
                    Err(_) => tracing::debug!(%uri, "command timed out"),
                }
            });
        }
        if let Some(mut set) = set {
            while set.join_next().await.is_some() {}
        }
    }

    /// Commands every reachable effector to stay where it is (a clean stop).
    pub async fn hold(&mut self) {
        let reads = self.gather().await;
        let commands = self
            .resources
            .iter()
            .zip(reads)
            .filter_map(|(b, r)| {
                let position = match (r, &b.source) {
                    (Read::Effector(e), _) => e.position,
                    (Read::Framed(frame), Source::Frame { local, .. }) => {
                        frame.effectors.get(local)?.position.clone()
                    }
                    _ => return None,
                };
                Some(cb_services::control::EffectorCommand {
                    effector: b.name().clone(),
                    position,
                })
            })
            .collect();
        let step = Step {
            commands,
            controllers: Vec::new(),
            state: State(Vec::new()),
        };
        self.command(&step, TraceContext::new_root()).await;
    }

    /// One-for-one: the controllers that use `name` (all of them when `None`) are restarted or,
    /// past the limit, removed.
    async fn fail(&mut self, name: Option<&ResourceName>, error: String) -> Cycle {
        self.fail_where(|_, spec| name.is_none_or(|n| uses(spec, n)), error)
            .await
    }

    /// One-for-one: the controllers `failed(priority, spec)` picks are restarted or, past the
    /// limit, removed.
    async fn fail_where(
        &mut self,
        failed: impl Fn(usize, &ControllerSpec) -> bool,
        error: String,
    ) -> Cycle {
        self.clean_cycles = 0;
        let specs = self.specs();
        let failed: Vec<usize> = (0..specs.len()).filter(|&i| failed(i, &specs[i])).collect();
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

/// A command sender for each effector read from a robot's frames.
fn senders(node: &Node, resources: &[Bound]) -> BTreeMap<ResourceName, CommandSender<Command>> {
    resources
        .iter()
        .filter(|b| b.role == Role::Effector && matches!(b.source, Source::Frame { .. }))
        .map(|b| (b.name().clone(), node.command_sender(&b.uri)))
        .collect()
}

fn uses(spec: &ControllerSpec, name: &ResourceName) -> bool {
    &spec.feedback == name || spec.reference.as_ref() == Some(name) || &spec.effector == name
}
