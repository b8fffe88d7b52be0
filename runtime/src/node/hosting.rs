//! Hosting services: what answers a service's requests (a [`Service`] behind a lock, or an actix
//! actor), its interleave (every request, from the network or from this node, goes through it),
//! its notifications, and the handle that withdraws it.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError, RwLock};

use serde_json::Value;
use tokio::task::JoinHandle;
use tracing::Instrument;

use super::service::apply;
use super::{Local, Node, NodeError, Service, ServiceActor, ServiceRequest, off_async, zerr};
use crate::ccr::{Interleave, Port};
use crate::wire::{
    self, Contract, ErrorBody, ErrorCode, Notification, Operation, Reply, Request, ServiceInfo,
    Status, TraceContext, Uri,
};

/// What answers a hosted service's requests.
pub(super) enum Backend {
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
pub(super) struct Hosted {
    pub(super) uri: Uri,
    pub(super) backend: Backend,
    pub(super) seq: AtomicU64,
    pub(super) dropped: AtomicBool,
    pub(super) bad_requests: AtomicU64,
    pub(super) publisher: zenoh::pubsub::Publisher<'static>,
    /// Requests, from the network and from this node alike, enter the interleave here.
    pub(super) requests: Requests,
    /// The liveliness token while the service runs: withdrawn when it is dropped (by a request
    /// or with its handle).
    pub(super) token: Mutex<Option<zenoh::liveliness::LivelinessToken>>,
}

impl Hosted {
    pub(super) fn info(&self) -> ServiceInfo {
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
    pub(super) async fn handle(&self, op: Operation) -> (Reply, Option<Notification>) {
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
    pub(super) fn publish(&self, n: Option<Notification>) {
        use zenoh::Wait;
        if let Some(n) = n
            && let Err(e) = self.publisher.put(wire::encode(&n)).wait()
        {
            tracing::warn!(uri = %self.uri, "cannot publish a state change: {e}");
        }
    }
}

/// A request on its way through a service's interleave.
pub(super) struct Pending {
    pub(super) op: Operation,
    pub(super) respond: Responder,
    pub(super) trace: TraceContext,
}

/// Where a request's reply goes: a Zenoh query's reply, or a caller in this node.
pub(super) enum Responder {
    Remote(zenoh::query::Query),
    Local(tokio::sync::oneshot::Sender<Reply>),
}

impl Responder {
    pub(super) async fn send(self, reply: Reply) -> Result<(), zenoh::Error> {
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
pub(super) struct Requests {
    pub(super) reads: Port<Pending>,
    pub(super) writes: Port<Pending>,
    pub(super) teardown: Option<Port<Pending>>,
    /// Set once a teardown has run and every receiver has returned: requests are then answered
    /// `dropped` by whoever posts them (under this lock, so none is left in a port unanswered).
    pub(super) closed: Mutex<bool>,
}

impl Requests {
    /// Posts a request to its group's port; gives it back once the service is torn down.
    pub(super) fn post(&self, pending: Pending) -> Option<Pending> {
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

pub(super) fn dropped_reply(uri: &Uri) -> Reply {
    Reply::error(ErrorCode::Dropped, format!("{uri} was dropped"))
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

impl Node {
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
                        let n = h.bad_requests.fetch_add(1, Ordering::Relaxed) + 1;
                        // A client sending bad requests in a loop must not flood the log: the
                        // first ten are logged, then the 16th, 32nd, 64th... (with the count),
                        // the rest at `debug`.
                        if n <= 10 || n.is_power_of_two() {
                            tracing::warn!(uri = %h.uri, refused = n, "refused a request: {e}");
                        } else {
                            tracing::debug!(uri = %h.uri, refused = n, "refused a request: {e}");
                        }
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
