//! A node: one Zenoh session on a multi-thread Tokio runtime owned here, the services it hosts,
//! and the client side (calls, subscriptions, directory lookups).
//!
//! Zenoh panics on a current-thread runtime, and actix's arbiters are current-thread, so the
//! session never runs on the caller's runtime: every async method spawns its work on the node's
//! own runtime and awaits the join handle, which works from any executor. Puts are the
//! exception: a Zenoh put is synchronous (never waiting for a subscriber; dropped under
//! congestion), so notifications and commands are put from the caller's own thread, saving the
//! hop.
//!
//! Requests to a service, from the network or from the same node, are taken through a CCR
//! [`Interleave`]: Get, Lookup and Subscribe run concurrently, Replace and Update exclusively,
//! and Drop exclusively too for a service that may refuse it and go on serving, or as the
//! teardown for one whose drop always ends it (a running law's stop). A payload that does not decode
//! gets a structured error reply, is counted, and the service goes on serving. Calls to a service
//! of the same node take a fast path: no bytes, no Zenoh. Frame streams and command inboxes
//! (`frames`) carry typed values between services, encoded only when they leave the process.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError, RwLock};
use std::time::Duration;

use serde_json::Value;
use tokio::runtime::Runtime;
use tokio::task::JoinHandle;

use crate::ccr::{DispatcherQueue, Interleave, Policy, Port};
use tracing::Instrument;

use crate::wire::{
    self, Contract, ErrorBody, ErrorCode, Notification, Operation, Reply, Request, Segment,
    ServiceInfo, Status, TraceContext, Uri,
};

mod config;
mod frames;
mod service;

pub use config::{Mode, NodeConfig};
pub use frames::{
    CommandInbox, CommandSender, FramePublisher, FrameStream, Message, Refused, Stamped,
};
use service::apply;
pub use service::{JsonService, Service, ServiceActor, ServiceError, ServiceRequest, merge_patch};

/// Why a node, a service or a call failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum NodeError {
    #[error("bad zenoh configuration: {0}")]
    Config(String),
    #[error("cannot start the node's runtime: {0}")]
    Runtime(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Wire(#[from] wire::WireError),
    #[error("`{0}` is already served by this node")]
    Taken(Uri),
    #[error("{uri}: {} ({:?})", .error.message, .error.code)]
    Remote { uri: Uri, error: ErrorBody },
    #[error("no service answered at `{0}`")]
    NotFound(Uri),
    #[error("`{0}` did not answer in time")]
    Timeout(Uri),
    #[error("the node is shutting down")]
    Closed,
    #[error("`{0}` carries another message type than the one asked for")]
    WrongMessage(Uri),
}

fn zerr(e: impl std::fmt::Display) -> NodeError {
    NodeError::Zenoh(e.to_string())
}

/// What answers a hosted service's requests.
enum Backend {
    /// A [`Service`] behind a lock, run by the node's own tasks.
    Direct(RwLock<Box<dyn Service>>),
    /// An actix actor, reached through its mailbox.
    Actor {
        recipient: actix::Recipient<ServiceRequest>,
        contract: Contract,
        ty: String,
        drop_ends: bool,
    },
}

/// A service as hosted: its backend, its notification sequence, its counters.
struct Hosted {
    uri: Uri,
    backend: Backend,
    seq: AtomicU64,
    dropped: AtomicBool,
    bad_requests: AtomicU64,
    publisher: zenoh::pubsub::Publisher<'static>,
    /// Requests, from the network and from this node alike, enter the interleave here.
    requests: Requests,
    /// The liveliness token while the service runs: withdrawn when it is dropped (by a request
    /// or with its handle).
    token: Mutex<Option<zenoh::liveliness::LivelinessToken>>,
}

impl Hosted {
    fn info(&self) -> ServiceInfo {
        let (contract, ty) = match &self.backend {
            Backend::Direct(lock) => {
                let s = lock.read().unwrap_or_else(PoisonError::into_inner);
                (s.contract(), s.type_name())
            }
            Backend::Actor { contract, ty, .. } => (contract.clone(), ty.clone()),
        };
        let status = if self.dropped.load(Ordering::SeqCst) {
            Status::Dropped
        } else {
            Status::Running
        };
        ServiceInfo {
            uri: self.uri.clone(),
            contract,
            ty,
            status,
        }
    }

    /// Handles one operation; returns the reply and, after a change, the notification to publish.
    async fn handle(&self, op: Operation) -> (Reply, Option<Notification>) {
        if self.dropped.load(Ordering::SeqCst) {
            return (dropped_reply(&self.uri), None);
        }
        let changes = matches!(op, Operation::Replace { .. } | Operation::Update { .. });
        let drops = matches!(op, Operation::Drop);
        let result = match (op, &self.backend) {
            (Operation::Subscribe, _) => Ok(Value::from(self.uri.state_key())),
            (Operation::Lookup, _) => {
                Ok(serde_json::to_value(self.info()).expect("info serializes"))
            }
            (op, Backend::Direct(lock)) => {
                if changes || drops {
                    apply(
                        &mut **lock.write().unwrap_or_else(PoisonError::into_inner),
                        op,
                    )
                } else {
                    Ok(lock.read().unwrap_or_else(PoisonError::into_inner).get())
                }
            }
            (op, Backend::Actor { recipient, .. }) => recipient
                .send(ServiceRequest(op))
                .await
                .unwrap_or_else(|_| {
                    Err(ErrorBody {
                        code: ErrorCode::Internal,
                        message: "the actor hosting the service has stopped".into(),
                    })
                }),
        };
        if drops && result.is_ok() {
            self.dropped.store(true, Ordering::SeqCst);
            // Gone from the live set at once; the directory lists it as dropped meanwhile.
            let token = self
                .token
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .take();
            if let Some(token) = token
                && let Err(e) = token.undeclare().await
            {
                tracing::warn!(uri = %self.uri, "cannot withdraw a dropped service's token: {e}");
            }
        }
        match result {
            Ok(state) => {
                let note = changes.then(|| Notification {
                    v: wire::VERSION,
                    seq: self.seq.fetch_add(1, Ordering::SeqCst) + 1,
                    state: state.clone(),
                });
                (Reply::ok(state), note)
            }
            Err(e) => (
                Reply {
                    v: wire::VERSION,
                    outcome: wire::Outcome::Error(e),
                },
                None,
            ),
        }
    }

    /// Puts a notification from this thread (a Zenoh put is synchronous, its `await` a ready
    /// future, and safe on a current-thread runtime).
    fn publish(&self, n: Option<Notification>) {
        use zenoh::Wait;
        if let Some(n) = n
            && let Err(e) = self.publisher.put(wire::encode(&n)).wait()
        {
            tracing::warn!(uri = %self.uri, "cannot publish a state change: {e}");
        }
    }
}

/// A request on its way through a service's interleave.
struct Pending {
    op: Operation,
    respond: Responder,
    trace: TraceContext,
}

/// Where a request's reply goes: a Zenoh query's reply, or a caller in this node.
enum Responder {
    Remote(zenoh::query::Query),
    Local(tokio::sync::oneshot::Sender<Reply>),
}

impl Responder {
    async fn send(self, reply: Reply) -> Result<(), zenoh::Error> {
        match self {
            Self::Remote(query) => {
                query
                    .reply(query.key_expr().clone(), wire::encode(&reply))
                    .await
            }
            // A caller that gave up (its timeout) no longer listens.
            Self::Local(tx) => {
                let _ = tx.send(reply);
                Ok(())
            }
        }
    }
}

/// The ports of a service's interleave: Get, Lookup and Subscribe concurrent; Replace, Update
/// and a Drop the service may refuse exclusive; the Drop of a service whose drop always ends it
/// ([`Service::drop_ends`]) its teardown.
struct Requests {
    reads: Port<Pending>,
    writes: Port<Pending>,
    teardown: Option<Port<Pending>>,
    /// Set once a teardown has run and every receiver has returned: requests are then answered
    /// `dropped` by whoever posts them (under this lock, so none is left in a port unanswered).
    closed: Mutex<bool>,
}

impl Requests {
    /// Posts a request to its group's port; gives it back once the service is torn down.
    fn post(&self, pending: Pending) -> Option<Pending> {
        let closed = self.closed.lock().unwrap_or_else(PoisonError::into_inner);
        if *closed {
            return Some(pending);
        }
        let port = match (&pending.op, &self.teardown) {
            (Operation::Drop, Some(teardown)) => teardown,
            (Operation::Replace { .. } | Operation::Update { .. } | Operation::Drop, _) => {
                &self.writes
            }
            _ => &self.reads,
        };
        port.post(pending);
        None
    }

    /// After the teardown: takes every request still in the ports, and any later one from
    /// [`post`](Self::post), to be answered `dropped`.
    fn close(&self) -> Vec<Pending> {
        let mut closed = self.closed.lock().unwrap_or_else(PoisonError::into_inner);
        *closed = true;
        let mut left = Vec::new();
        for port in [&self.reads, &self.writes]
            .into_iter()
            .chain(self.teardown.as_ref())
        {
            while let Some(p) = port.try_take() {
                left.push(p);
            }
        }
        left
    }
}

fn dropped_reply(uri: &Uri) -> Reply {
    Reply::error(ErrorCode::Dropped, format!("{uri} was dropped"))
}

type Local = Arc<Mutex<BTreeMap<Uri, Arc<Hosted>>>>;

/// A running node. Dropping it closes its session and stops its runtime.
pub struct Node {
    name: Segment,
    timeout: Duration,
    /// Taken only by `drop`.
    session: Option<zenoh::Session>,
    local: Local,
    /// Frame streams and command inboxes, for the in-process path.
    frames: frames::Shared,
    queue: DispatcherQueue,
    tasks: Vec<JoinHandle<()>>,
    /// The node's actix arbiter, where its actors (and the tasks that talk to them) run.
    actors: Actors,
    runtime: Option<Runtime>,
}

/// An actix system on a thread of its own: its arbiter hosts the node's actors.
struct Actors {
    arbiter: actix::ArbiterHandle,
    system: actix::System,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Actors {
    fn start(name: &Segment) -> Result<Self, NodeError> {
        let (tx, rx) = std::sync::mpsc::channel();
        let thread = std::thread::Builder::new()
            .name(format!("cb-actors-{name}"))
            .spawn(move || {
                let runner = actix::System::new();
                let _ = tx.send((actix::System::current(), actix::Arbiter::current()));
                if let Err(e) = runner.run() {
                    tracing::error!("the node's actor system ended: {e}");
                }
            })
            .map_err(|e| NodeError::Runtime(e.to_string()))?;
        let (system, arbiter) = rx
            .recv()
            .map_err(|_| NodeError::Runtime("the actor system did not start".into()))?;
        Ok(Self {
            arbiter,
            system,
            thread: Some(thread),
        })
    }
}

impl Drop for Actors {
    fn drop(&mut self) {
        self.system.stop();
        // A node whose last handle goes on its own actor thread (a law ending there) lets the
        // thread end by itself.
        if let Some(thread) = self.thread.take()
            && thread.thread().id() != std::thread::current().id()
        {
            let _ = thread.join();
        }
    }
}

impl std::fmt::Debug for Node {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Node").field("name", &self.name).finish()
    }
}

/// A hosted service; dropping it withdraws the service (its token, queryable and publisher).
pub struct ServiceHandle {
    uri: Uri,
    hosted: Arc<Hosted>,
    local: Local,
    /// What must be dropped outside an async context (see [`off_async`]).
    interleave: Option<Interleave>,
    receiver: JoinHandle<()>,
}

impl std::fmt::Debug for ServiceHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServiceHandle")
            .field("uri", &self.uri)
            .finish()
    }
}

impl ServiceHandle {
    pub fn uri(&self) -> &Uri {
        &self.uri
    }

    /// Requests refused because they did not decode.
    pub fn bad_requests(&self) -> u64 {
        self.hosted.bad_requests.load(Ordering::Relaxed)
    }

    /// Whether anyone subscribes to the service's state changes now, in this node or elsewhere
    /// (as far as this node has heard): a service whose state is costly to build can skip it
    /// when nobody watches. Works from any executor.
    pub async fn is_watched(&self) -> bool {
        self.hosted
            .publisher
            .matching_status()
            .await
            .is_ok_and(|s| s.matching())
    }

    /// Publishes `state` as the service's next state-change notification, for a service whose
    /// state changes from within (a sensor's reading, a running law's status) rather than by a
    /// request. Works from any thread or executor: a Zenoh put is synchronous and never waits
    /// for a subscriber (under congestion it is dropped, as a late notification would be
    /// superseded anyway).
    pub fn notify(&self, state: Value) {
        let note = Notification {
            v: wire::VERSION,
            seq: self.hosted.seq.fetch_add(1, Ordering::SeqCst) + 1,
            state,
        };
        self.hosted.publish(Some(note));
    }
}

impl Drop for ServiceHandle {
    fn drop(&mut self) {
        self.receiver.abort();
        let hosted = self
            .local
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .remove(&self.uri);
        let token = self
            .hosted
            .token
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        let interleave = self.interleave.take();
        off_async(move || drop((hosted, interleave, token)));
    }
}

/// Runs `f` (a drop of Zenoh objects or of a runtime) where it may block: on a plain thread when
/// called from within a Tokio runtime, directly otherwise. Zenoh's synchronous undeclare panics
/// on a current-thread runtime and Tokio refuses to drop a runtime from async code, so handles
/// and nodes dropped in async code (an actix actor, a `block_on`) go through here.
fn off_async(f: impl FnOnce() + Send) {
    if tokio::runtime::Handle::try_current().is_ok() {
        std::thread::scope(|scope| {
            let _ = scope.spawn(f).join();
        });
    } else {
        f();
    }
}

/// A stream of a service's state changes.
pub struct Subscription {
    subscriber: Option<
        zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    >,
}

impl Drop for Subscription {
    fn drop(&mut self) {
        let subscriber = self.subscriber.take();
        off_async(move || drop(subscriber));
    }
}

impl std::fmt::Debug for Subscription {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Subscription").finish()
    }
}

impl Subscription {
    /// The next notification; notifications that do not decode are skipped with a warning.
    pub async fn next(&self) -> Option<Notification> {
        loop {
            let subscriber = self.subscriber.as_ref()?;
            let sample = subscriber.recv_async().await.ok()?;
            match serde_json::from_slice::<Notification>(&sample.payload().to_bytes()) {
                Ok(n) => return Some(n),
                Err(e) => tracing::warn!("skipping a notification that does not decode: {e}"),
            }
        }
    }
}

/// How [`Node::partner`] finds the service it needs (DSS partner creation policies).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PartnerPolicy {
    /// Use a live service of that kind and name on any node; fail if there is none.
    UseExisting,
    /// Use a live one if there is one, else create it on this node.
    UseExistingOrCreate,
    /// Create it on this node (fails if this node already serves that name).
    CreateAlways,
}

/// A partner service: where it is, and the handle if this node created it.
#[derive(Debug)]
pub struct Partner {
    pub uri: Uri,
    pub created: Option<ServiceHandle>,
}

/// Which services a lookup returns; `None` matches anything.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Filter {
    pub kind: Option<String>,
    pub ty: Option<String>,
    pub name: Option<String>,
}

impl Filter {
    fn matches(&self, info: &ServiceInfo) -> bool {
        self.kind
            .as_deref()
            .is_none_or(|k| info.uri.kind.as_str() == k)
            && self
                .name
                .as_deref()
                .is_none_or(|n| info.uri.name.as_str() == n)
            && self.ty.as_deref().is_none_or(|t| info.ty == t)
    }
}

impl Node {
    /// Starts a node: its runtime, its Zenoh session and its directory queryable. Blocks until the
    /// session is open (call it from synchronous code, or from a blocking section).
    pub fn start(config: &NodeConfig) -> Result<Self, NodeError> {
        let name = Segment::new(&config.name)?;
        let zconfig = config.zenoh()?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(config.threads.get())
            .thread_name(format!("cb-node-{name}"))
            .enable_all()
            .build()
            .map_err(|e| NodeError::Runtime(e.to_string()))?;
        let (tx, rx) = std::sync::mpsc::channel();
        runtime.spawn(async move {
            let _ = tx.send(zenoh::open(zconfig).await);
        });
        let wait = config.open_timeout;
        let session = rx
            .recv_timeout(wait)
            .map_err(|_| NodeError::Zenoh(format!("the session did not open within {wait:?}")))?
            .map_err(zerr)?;
        let queue = DispatcherQueue::new(
            format!("node-{name}"),
            Policy::Unconstrained,
            config.workers,
            runtime.handle(),
        );
        let local: Local = Arc::default();
        let name_for_actors = name.clone();
        let mut node = Self {
            name,
            timeout: config.timeout,
            session: Some(session),
            local,
            frames: frames::Shared::default(),
            queue,
            tasks: Vec::new(),
            actors: Actors::start(&name_for_actors)?,
            runtime: Some(runtime),
        };
        let directory = node.spawn_directory()?;
        node.tasks.push(directory);
        Ok(node)
    }

    fn zenoh(&self) -> &zenoh::Session {
        self.session.as_ref().expect("the session lives until drop")
    }

    fn runtime(&self) -> &Runtime {
        self.runtime.as_ref().expect("the runtime lives until drop")
    }

    /// Runs `f` on the node's runtime and waits for it from any executor.
    async fn on_runtime<T: Send + 'static>(
        &self,
        f: impl Future<Output = T> + Send + 'static,
    ) -> Result<T, NodeError> {
        self.runtime().spawn(f).await.map_err(|_| NodeError::Closed)
    }

    /// Blocks on `f` on the node's runtime (for synchronous callers).
    fn block<T: Send + 'static>(
        &self,
        f: impl Future<Output = T> + Send + 'static,
    ) -> Result<T, NodeError> {
        let (tx, rx) = std::sync::mpsc::channel();
        self.runtime().spawn(async move {
            let _ = tx.send(f.await);
        });
        rx.recv().map_err(|_| NodeError::Closed)
    }

    pub fn name(&self) -> &Segment {
        &self.name
    }

    /// Runs a task on the node's runtime (where Zenoh may be used); it stops with the node.
    pub fn spawn(&self, task: impl Future<Output = ()> + Send + 'static) -> JoinHandle<()> {
        self.runtime().spawn(task)
    }

    /// The node's actix arbiter (one thread, a current-thread runtime): start the node's actors
    /// in it (`Actor::start_in_arbiter`), and run there what talks to them most, so their
    /// messages stay on one thread. Zenoh is not used there directly: the node's own async
    /// methods hop to its multi-thread runtime.
    pub fn arbiter(&self) -> &actix::ArbiterHandle {
        &self.actors.arbiter
    }

    /// The Zenoh session (for benchmarks and tools that speak raw Zenoh).
    pub fn session(&self) -> &zenoh::Session {
        self.zenoh()
    }

    fn spawn_directory(&self) -> Result<JoinHandle<()>, NodeError> {
        let session = self.zenoh().clone();
        let key = wire::directory_key(&self.name);
        let declare_key = key.clone();
        let queryable = self
            .block(async move { session.declare_queryable(declare_key).await })?
            .map_err(zerr)?;
        let local = Arc::clone(&self.local);
        Ok(self.runtime().spawn(async move {
            while let Ok(query) = queryable.recv_async().await {
                let infos: Vec<ServiceInfo> = local
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .values()
                    .map(|h| h.info())
                    .collect();
                let body = wire::encode(&Reply::ok(
                    serde_json::to_value(infos).expect("infos serialize"),
                ));
                // Reply under this node's own key: replies to `cb/@dir/*` from different nodes must
                // not share a key, or consolidation would keep only one of them.
                if let Err(e) = query.reply(key.clone(), body).await {
                    tracing::warn!("cannot answer a directory query: {e}");
                }
            }
        }))
    }

    /// Serves `service` at `cb/<node>/<kind>/<name>` until the handle is dropped. Blocks until
    /// the service is declared (call it from synchronous code; async code uses
    /// [`serve_async`](Self::serve_async)).
    pub fn serve(
        &self,
        kind: &str,
        name: &str,
        service: impl Service,
    ) -> Result<ServiceHandle, NodeError> {
        let uri = Uri::new(self.name.as_str(), kind, name)?;
        let declared = self.block(declare(self.zenoh().clone(), uri.clone()))?;
        self.host(
            uri,
            Backend::Direct(RwLock::new(Box::new(service))),
            declared,
        )
    }

    /// [`serve`](Self::serve) for async callers.
    pub async fn serve_async(
        &self,
        kind: &str,
        name: &str,
        service: impl Service,
    ) -> Result<ServiceHandle, NodeError> {
        self.declare_and_host(kind, name, Backend::Direct(RwLock::new(Box::new(service))))
            .await
    }

    /// Serves a service hosted by an actix actor (for example a [`ServiceActor`]): requests reach
    /// it through its mailbox, so its state lives in the actor and nowhere else.
    pub async fn serve_actor(
        &self,
        kind: &str,
        name: &str,
        recipient: actix::Recipient<ServiceRequest>,
        contract: Contract,
        ty: &str,
    ) -> Result<ServiceHandle, NodeError> {
        self.declare_and_host(
            kind,
            name,
            Backend::Actor {
                recipient,
                contract,
                ty: ty.to_string(),
                drop_ends: false,
            },
        )
        .await
    }

    /// Serves `service` from an actix actor of its own on the node's arbiter (a
    /// [`ServiceActor`]): requests reach it through the actor's mailbox, one at a time, on the
    /// arbiter's thread; the actor stops when the handle is dropped. Blocks until the service is
    /// declared (async code uses [`serve_as_actor_async`](Self::serve_as_actor_async)).
    pub fn serve_as_actor<S: Service + Unpin>(
        &self,
        kind: &str,
        name: &str,
        service: S,
    ) -> Result<ServiceHandle, NodeError> {
        let uri = Uri::new(self.name.as_str(), kind, name)?;
        let declared = self.block(declare(self.zenoh().clone(), uri.clone()))?;
        let backend = self.actor_backend(service);
        self.host(uri, backend, declared)
    }

    /// [`serve_as_actor`](Self::serve_as_actor) for async callers.
    pub async fn serve_as_actor_async<S: Service + Unpin>(
        &self,
        kind: &str,
        name: &str,
        service: S,
    ) -> Result<ServiceHandle, NodeError> {
        let backend = self.actor_backend(service);
        self.declare_and_host(kind, name, backend).await
    }

    fn actor_backend<S: Service + Unpin>(&self, service: S) -> Backend {
        use actix::Actor;
        let (contract, ty, drop_ends) =
            (service.contract(), service.type_name(), service.drop_ends());
        let addr = ServiceActor::start_in_arbiter(self.arbiter(), move |_| ServiceActor(service));
        Backend::Actor {
            recipient: addr.recipient(),
            contract,
            ty,
            drop_ends,
        }
    }

    async fn declare_and_host(
        &self,
        kind: &str,
        name: &str,
        backend: Backend,
    ) -> Result<ServiceHandle, NodeError> {
        let uri = Uri::new(self.name.as_str(), kind, name)?;
        let declared = self
            .on_runtime(declare(self.zenoh().clone(), uri.clone()))
            .await?;
        self.host(uri, backend, declared)
    }

    fn host(
        &self,
        uri: Uri,
        backend: Backend,
        declared: Result<Declared, zenoh::Error>,
    ) -> Result<ServiceHandle, NodeError> {
        let (queryable, publisher, token) = declared.map_err(zerr)?;
        let mut local = self.local.lock().unwrap_or_else(PoisonError::into_inner);
        if local.contains_key(&uri) {
            return Err(NodeError::Taken(uri));
        }
        let teardown = match &backend {
            Backend::Direct(lock) => lock
                .read()
                .unwrap_or_else(PoisonError::into_inner)
                .drop_ends(),
            Backend::Actor { drop_ends, .. } => *drop_ends,
        };
        let requests = Requests {
            reads: Port::new(),
            writes: Port::new(),
            teardown: teardown.then(Port::new),
            closed: Mutex::new(false),
        };
        let hosted = Arc::new(Hosted {
            uri: uri.clone(),
            backend,
            seq: AtomicU64::new(0),
            dropped: AtomicBool::new(false),
            bad_requests: AtomicU64::new(0),
            publisher,
            requests,
            token: Mutex::new(Some(token)),
        });
        local.insert(uri.clone(), Arc::clone(&hosted));
        drop(local);

        // Every request goes through the interleave. A dropped service answers `dropped` until
        // its handle goes; after a teardown nothing else runs.
        let answer = |h: Arc<Hosted>| {
            move |p: Pending| {
                let h = Arc::clone(&h);
                let span = tracing::info_span!(
                    "cb.request",
                    uri = %h.uri,
                    op = p.op.name(),
                    trace_id = %p.trace.trace_hex()
                );
                async move {
                    let (reply, change) = h.handle(p.op).await;
                    h.publish(change);
                    p.respond
                        .send(reply)
                        .await
                        .map_err(|e| e.to_string().into())
                }
                .instrument(span)
            }
        };
        let ports = &hosted.requests;
        let mut builder = Interleave::builder(&self.queue)
            .concurrent(&ports.reads, answer(Arc::clone(&hosted)))
            .exclusive(&ports.writes, answer(Arc::clone(&hosted)));
        if let Some(teardown) = &ports.teardown {
            builder = builder.teardown(teardown, answer(Arc::clone(&hosted)));
        }
        let interleave = builder.activate();
        if teardown {
            // What the teardown left in the ports, and whatever comes after, is answered here.
            let (stopped, h) = (interleave.stopped(), Arc::clone(&hosted));
            self.runtime().spawn(async move {
                stopped.await;
                for p in h.requests.close() {
                    let _ = p.respond.send(dropped_reply(&h.uri)).await;
                }
            });
        }

        let h = Arc::clone(&hosted);
        let receiver = self.runtime().spawn(async move {
            while let Ok(query) = queryable.recv_async().await {
                let bytes = query
                    .payload()
                    .map(|p| p.to_bytes().into_owned())
                    .unwrap_or_default();
                match wire::decode_request(&bytes) {
                    Ok(_) if h.dropped.load(Ordering::SeqCst) => {
                        let reply = wire::encode(&dropped_reply(&h.uri));
                        if let Err(e) = query.reply(query.key_expr().clone(), reply).await {
                            tracing::warn!("cannot answer: {e}");
                        }
                    }
                    Ok(Request { op, .. }) => {
                        let trace = query
                            .attachment()
                            .and_then(|a| {
                                a.try_to_string().ok().and_then(|s| TraceContext::parse(&s))
                            })
                            .unwrap_or_else(TraceContext::new_root);
                        let pending = Pending {
                            op,
                            respond: Responder::Remote(query),
                            trace,
                        };
                        if let Some(p) = h.requests.post(pending) {
                            let _ = p.respond.send(dropped_reply(&h.uri)).await;
                        }
                    }
                    Err(e) => {
                        h.bad_requests.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(uri = %h.uri, "refused a request: {e}");
                        let reply = wire::encode(&Reply::error(e.code(), e.to_string()));
                        if let Err(e) = query.reply(query.key_expr().clone(), reply).await {
                            tracing::warn!("cannot answer: {e}");
                        }
                    }
                }
            }
        });
        Ok(ServiceHandle {
            uri,
            hosted,
            local: Arc::clone(&self.local),
            interleave: Some(interleave),
            receiver,
        })
    }

    /// Calls `op` on the service at `uri`: in process without encoding when this node hosts it,
    /// over Zenoh otherwise. Starts a new trace.
    pub async fn call(&self, uri: &Uri, op: Operation) -> Result<Value, NodeError> {
        self.call_traced(uri, op, TraceContext::new_root()).await
    }

    /// [`call`](Self::call) within an existing trace: the request carries `trace` to the service.
    pub async fn call_traced(
        &self,
        uri: &Uri,
        op: Operation,
        trace: TraceContext,
    ) -> Result<Value, NodeError> {
        let span = tracing::info_span!("cb.call", uri = %uri, op = op.name(), trace_id = %trace.trace_hex());
        async move {
            let local = self
                .local
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .get(uri)
                .cloned();
            if let Some(hosted) = local {
                let reply = if hosted.dropped.load(Ordering::SeqCst) {
                    dropped_reply(uri)
                } else {
                    // Through the service's interleave, as a request from the network.
                    let (tx, rx) = tokio::sync::oneshot::channel();
                    let pending = Pending {
                        op,
                        respond: Responder::Local(tx),
                        trace,
                    };
                    match hosted.requests.post(pending) {
                        Some(_) => dropped_reply(uri),
                        None => match tokio::time::timeout(self.timeout, rx).await {
                            Ok(Ok(reply)) => reply,
                            // Taken by no handler: the service went meanwhile.
                            Ok(Err(_)) => return Err(NodeError::NotFound(uri.clone())),
                            Err(_) => return Err(NodeError::Timeout(uri.clone())),
                        },
                    }
                };
                return reply.into_result().map_err(|error| NodeError::Remote {
                    uri: uri.clone(),
                    error,
                });
            }
            let bytes = wire::encode(&Request::new(op));
            let reply = self.get(uri, bytes, Some(trace.child())).await?;
            let reply = wire::decode_reply(&reply)?;
            reply.into_result().map_err(|error| NodeError::Remote {
                uri: uri.clone(),
                error,
            })
        }
        .instrument(span)
        .await
    }

    /// Sends raw bytes to `uri` and returns the raw reply (for clients testing the wire format).
    pub async fn call_raw(&self, uri: &Uri, payload: Vec<u8>) -> Result<Vec<u8>, NodeError> {
        self.get(uri, payload, None).await
    }

    /// One Zenoh get: the first reply's bytes; [`NodeError::NotFound`] when no queryable matched
    /// (the get ends with no reply), [`NodeError::Timeout`] when none answered within the node's
    /// timeout. Our own timer decides the timeout; Zenoh's is set longer, so a Zenoh error reply
    /// is only ever a queryable's own error.
    async fn get(
        &self,
        uri: &Uri,
        payload: Vec<u8>,
        trace: Option<TraceContext>,
    ) -> Result<Vec<u8>, NodeError> {
        /// How the first reply came out.
        enum First {
            Bytes(Vec<u8>),
            ErrorReply(String),
            NoReply,
            Elapsed,
        }
        let session = self.zenoh().clone();
        let (key, timeout) = (uri.key(), self.timeout);
        let attachment = trace.map(|t| t.to_traceparent());
        let first = self
            .on_runtime(async move {
                let replies = session
                    .get(key)
                    .payload(payload)
                    .attachment(attachment)
                    .timeout(timeout.saturating_mul(2))
                    .await?;
                Ok::<_, zenoh::Error>(
                    match tokio::time::timeout(timeout, replies.recv_async()).await {
                        Err(_) => First::Elapsed,
                        Ok(Err(_)) => First::NoReply,
                        Ok(Ok(reply)) => match reply.result() {
                            Ok(sample) => First::Bytes(sample.payload().to_bytes().into_owned()),
                            Err(err) => First::ErrorReply(
                                err.payload()
                                    .try_to_string()
                                    .map(|s| s.into_owned())
                                    .unwrap_or_default(),
                            ),
                        },
                    },
                )
            })
            .await?
            .map_err(zerr)?;
        match first {
            First::Bytes(bytes) => Ok(bytes),
            First::ErrorReply(text) => Err(NodeError::Zenoh(text)),
            First::NoReply => Err(NodeError::NotFound(uri.clone())),
            First::Elapsed => Err(NodeError::Timeout(uri.clone())),
        }
    }

    /// Subscribes to the state changes of the service at `uri`.
    pub async fn subscribe(&self, uri: &Uri) -> Result<Subscription, NodeError> {
        let session = self.zenoh().clone();
        let key = uri.state_key();
        let subscriber = self
            .on_runtime(async move { session.declare_subscriber(key).await })
            .await?
            .map_err(zerr)?;
        Ok(Subscription {
            subscriber: Some(subscriber),
        })
    }

    /// Finds or creates the partner service `kind`/`name` by `policy`; `create` makes the service
    /// when one must be created.
    pub async fn partner<S: Service>(
        &self,
        kind: &str,
        name: &str,
        policy: PartnerPolicy,
        create: impl FnOnce() -> S,
    ) -> Result<Partner, NodeError> {
        if policy != PartnerPolicy::CreateAlways {
            let filter = Filter {
                kind: Some(kind.into()),
                name: Some(name.into()),
                ty: None,
            };
            if let Some(found) = self.lookup(&filter).await?.into_iter().next() {
                return Ok(Partner {
                    uri: found.uri,
                    created: None,
                });
            }
            if policy == PartnerPolicy::UseExisting {
                return Err(NodeError::NotFound(Uri::new(
                    self.name.as_str(),
                    kind,
                    name,
                )?));
            }
        }
        let handle = self.serve_async(kind, name, create()).await?;
        Ok(Partner {
            uri: handle.uri().clone(),
            created: Some(handle),
        })
    }

    /// The live services of every node that match `filter`, sorted by URI. A service is listed
    /// only while its liveliness token stands, so a service of a crashed process is gone.
    pub async fn lookup(&self, filter: &Filter) -> Result<Vec<ServiceInfo>, NodeError> {
        let session = self.zenoh().clone();
        let timeout = self.timeout;
        let (live, infos) = self
            .on_runtime(async move {
                let mut live = Vec::new();
                let tokens = session.liveliness().get(wire::LIVE_ALL).timeout(timeout).await?;
                while let Ok(reply) = tokens.recv_async().await {
                    if let Ok(sample) = reply.result()
                        && let Ok(uri) = Uri::from_live_key(sample.key_expr().as_str())
                    {
                        live.push(uri);
                    }
                }
                let mut infos = Vec::new();
                let replies = session
                    .get(wire::DIRECTORY_ALL)
                    .target(zenoh::query::QueryTarget::All)
                    .consolidation(zenoh::query::ConsolidationMode::None)
                    .timeout(timeout)
                    .await?;
                while let Ok(reply) = replies.recv_async().await {
                    let Ok(sample) = reply.result() else { continue };
                    let parsed = wire::decode_reply(&sample.payload().to_bytes())
                        .ok()
                        .and_then(|r| r.into_result().ok())
                        .and_then(|v| serde_json::from_value::<Vec<ServiceInfo>>(v).ok());
                    match parsed {
                        Some(list) => infos.extend(list),
                        None => tracing::warn!(key = %sample.key_expr(), "skipping a directory reply that does not decode"),
                    }
                }
                Ok::<_, zenoh::Error>((live, infos))
            })
            .await?
            .map_err(zerr)?;
        let mut out: Vec<ServiceInfo> = infos
            .into_iter()
            .filter(|i| live.contains(&i.uri) && filter.matches(i))
            .collect();
        out.sort_by(|a, b| a.uri.cmp(&b.uri));
        out.dedup_by(|a, b| a.uri == b.uri);
        Ok(out)
    }
}

/// What a hosted service declares on the session.
type Declared = (
    zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<zenoh::query::Query>>,
    zenoh::pubsub::Publisher<'static>,
    zenoh::liveliness::LivelinessToken,
);

async fn declare(session: zenoh::Session, uri: Uri) -> Result<Declared, zenoh::Error> {
    let q = session.declare_queryable(uri.key()).await?;
    let p = session.declare_publisher(uri.state_key()).await?;
    let t = session.liveliness().declare_token(uri.live_key()).await?;
    Ok((q, p, t))
}

impl Drop for Node {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
        let session = self.session.take();
        let runtime = self.runtime.take();
        off_async(move || {
            if let Some(runtime) = runtime {
                // Close the session before the runtime shuts down: a close still running during
                // shutdown would start timers on a dying runtime, which panics.
                if let Some(session) = session.clone() {
                    runtime.block_on(async move {
                        let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
                    });
                }
                runtime.shutdown_timeout(Duration::from_millis(200));
            }
            drop(session);
        });
    }
}
