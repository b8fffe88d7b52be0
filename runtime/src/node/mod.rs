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
//! [`Interleave`](crate::ccr::Interleave) (`hosting`): Get, Lookup and Subscribe run concurrently, Replace and Update exclusively,
//! and Drop exclusively too for a service that may refuse it and go on serving, or as the
//! teardown for one whose drop always ends it (a running law's stop). A payload that does not decode
//! gets a structured error reply, is counted, and the service goes on serving. Calls to a service
//! of the same node take a fast path: no bytes, no Zenoh. Frame streams and command inboxes
//! (`frames`) carry typed values between services, encoded only when they leave the process.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use serde_json::Value;
use tokio::runtime::Runtime;
use tokio::task::JoinHandle;

use crate::ccr::{DispatcherQueue, Policy};
use tracing::Instrument;

use crate::wire::{
    self, ErrorBody, Notification, Operation, Reply, Request, Segment, ServiceInfo, TraceContext,
    Uri,
};

mod config;
mod frames;
mod hosting;
mod service;

pub use config::{Mode, NodeConfig};
pub use frames::{
    CommandInbox, CommandSender, FramePublisher, FrameStream, Message, PACKED_MAGIC, Packing,
    Refused, Stamped, Unpacked, pack_frame, unpack_frame, unpack_frame_into,
};
pub use hosting::ServiceHandle;
use hosting::{Hosted, Pending, Responder, dropped_reply};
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
    /// The next notification that has already arrived, without waiting (`None`: none has);
    /// notifications that do not decode are skipped with a warning.
    pub fn try_next(&self) -> Option<Notification> {
        let subscriber = self.subscriber.as_ref()?;
        while let Ok(Some(sample)) = subscriber.try_recv() {
            match serde_json::from_slice::<Notification>(&sample.payload().to_bytes()) {
                Ok(n) => return Some(n),
                Err(e) => tracing::warn!("skipping a notification that does not decode: {e}"),
            }
        }
        None
    }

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
                // Through the service's interleave, as a request from the network (a dropped
                // service answers `dropped` from there).
                let (tx, rx) = tokio::sync::oneshot::channel();
                let pending = Pending {
                    op,
                    respond: Responder::Local(tx),
                    trace,
                };
                let reply = match hosted.requests.post(pending) {
                    Some(_) => dropped_reply(uri),
                    None => match tokio::time::timeout(self.timeout, rx).await {
                        Ok(Ok(reply)) => reply,
                        // Taken by no handler: the service went meanwhile.
                        Ok(Err(_)) => return Err(NodeError::NotFound(uri.clone())),
                        Err(_) => return Err(NodeError::Timeout(uri.clone())),
                    },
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
