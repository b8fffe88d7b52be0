//! Frames and commands: typed streams between services, encoded only at a process's boundary.
//!
//! A **frame stream** is one publisher's latest value, sent as often as it changes (a robot's
//! state once per control step) on `<uri>/@frame`. A subscriber in the same node shares the
//! publisher's values (an `Arc`, never encoded); one elsewhere gets them over Zenoh, decoded
//! once on arrival. Every subscriber sees the latest frame and no queue: a slow one skips frames
//! (counted from the gaps in their sequence numbers) and never holds the publisher up.
//!
//! A **command inbox** takes values put on `<uri>/@command` (an effector's position targets). A
//! sender in the same node calls the inbox's handler directly with the typed value; one
//! elsewhere puts the encoded value over Zenoh. A put has no reply: a value that does not decode,
//! or that the handler refuses, is counted and logged, and the inbox goes on taking commands.
//!
//! On the wire both are envelopes `{"v": 1, "seq": n, "state": <value>}` (see
//! [`wire::encode_envelope`]).

use std::any::Any;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError, Weak};
use std::time::Instant;

use serde::Serialize;
use serde::de::DeserializeOwned;
use tokio::sync::watch;

use super::{Node, NodeError, off_async, zerr};
use crate::wire::{self, TraceContext, Uri};

/// `Debug` for a handle that holds Zenoh objects: what it is for, its URI.
macro_rules! uri_debug {
    ($ty:ident $(<$g:ident>)?) => {
        impl<$($g: Message)?> std::fmt::Debug for $ty$(<$g>)? {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.debug_struct(stringify!($ty))
                    .field("uri", &self.uri)
                    .finish()
            }
        }
    };
}

/// A value carried by a frame stream or a command inbox: typed inside a process, converted to
/// its wire form only when it leaves one.
pub trait Message: Send + Sync + Sized + 'static {
    /// The JSON form, as documented for clients.
    type Wire: Serialize + DeserializeOwned;
    fn to_wire(&self) -> Self::Wire;
    /// Checks and converts a received wire value; the error says what is wrong with it.
    fn from_wire(wire: Self::Wire) -> Result<Self, Refused>;
}

/// Why a frame or a command was refused (it decoded, but breaks its contract, or its handler
/// would not take it): for the log and the refusal counts, never matched on.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Refused(String);

impl Refused {
    pub fn new(reason: impl std::fmt::Display) -> Self {
        Self(reason.to_string())
    }
}

/// A frame with its sequence number, the moment it reached this process, and its trace (begun
/// where it was published, carried in the put's attachment as a `traceparent`).
#[derive(Debug)]
pub struct Stamped<T> {
    pub seq: u64,
    pub frame: Arc<T>,
    pub at: Instant,
    pub trace: TraceContext,
}

impl<T> Clone for Stamped<T> {
    fn clone(&self) -> Self {
        Self {
            seq: self.seq,
            frame: Arc::clone(&self.frame),
            at: self.at,
            trace: self.trace,
        }
    }
}

/// A sample's envelope decoded and checked into `T`, with its `seq`.
fn decode<T: Message>(sample: &zenoh::sample::Sample) -> Result<(u64, T), Refused> {
    let bytes = sample.payload().to_bytes();
    let (seq, wire) = wire::decode_envelope::<T::Wire>(&bytes).map_err(Refused::new)?;
    Ok((seq, T::from_wire(wire)?))
}

/// The trace context in a sample's attachment, if it carries one.
fn trace_of(sample: &zenoh::sample::Sample) -> Option<TraceContext> {
    let text = sample.attachment()?.try_to_string().ok()?;
    TraceContext::parse(&text)
}

type Slot<T> = watch::Sender<Option<Stamped<T>>>;

/// What this node publishes and takes, by key, for the in-process path.
#[derive(Default)]
pub(super) struct Registry {
    frames: HashMap<String, Arc<dyn Any + Send + Sync>>,
    inboxes: HashMap<String, Arc<dyn Any + Send + Sync>>,
}

pub(super) type Shared = Arc<Mutex<Registry>>;

fn registry(shared: &Shared) -> std::sync::MutexGuard<'_, Registry> {
    shared.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Publishes a frame stream (see the module documentation). Dropping it ends the stream; its
/// subscribers in this node see it closed.
pub struct FramePublisher<T: Message> {
    uri: Uri,
    slot: Arc<Slot<T>>,
    seq: AtomicU64,
    registry: Weak<Mutex<Registry>>,
    /// The network side (taken only by `drop`, which lets it go off async code).
    remote: Option<Arc<Remote>>,
    /// Frames for the pump, from callers that may not block (a current-thread runtime).
    pending: Slot<T>,
    pump: tokio::task::JoinHandle<()>,
}

/// A frame stream's network side: its Zenoh publisher, and whether anyone elsewhere subscribes.
struct Remote {
    publisher: zenoh::pubsub::Publisher<'static>,
    matching: Arc<AtomicBool>,
    _listener: zenoh::matching::MatchingListener<()>,
}

impl Remote {
    /// A frame's bytes, or `None` (logged) for one over the payload limit.
    fn encode<T: Message>(uri: &Uri, seq: u64, frame: &T) -> Option<Vec<u8>> {
        let bytes = wire::encode_envelope(seq, &frame.to_wire());
        if bytes.len() > wire::MAX_PAYLOAD {
            tracing::warn!(%uri, size = bytes.len(), "a frame is larger than the payload limit; not sent");
            return None;
        }
        Some(bytes)
    }

    /// Encodes and puts one frame, from a caller that may block (never for long: puts drop
    /// under congestion rather than wait).
    fn put<T: Message>(&self, uri: &Uri, seq: u64, frame: &T, trace: TraceContext) {
        use zenoh::Wait;
        let Some(bytes) = Self::encode(uri, seq, frame) else {
            return;
        };
        let put = self.publisher.put(bytes).attachment(trace.to_traceparent());
        if let Err(e) = put.wait() {
            tracing::warn!(%uri, "cannot publish a frame: {e}");
        }
    }
}

/// Whether this thread may make a blocking Zenoh call: not within a current-thread runtime
/// (where Zenoh's blocking calls panic), anywhere else yes.
fn may_block() -> bool {
    tokio::runtime::Handle::try_current().map_or(true, |h| {
        h.runtime_flavor() != tokio::runtime::RuntimeFlavor::CurrentThread
    })
}

uri_debug!(FramePublisher<T>);

impl<T: Message> FramePublisher<T> {
    pub fn uri(&self) -> &Uri {
        &self.uri
    }

    /// Publishes the next frame: subscribers in this node share it, and it is encoded for the
    /// network only while someone elsewhere subscribes — right here, or, from a current-thread
    /// runtime, by a task of the node's that skips to the latest frame if it falls behind.
    /// Never waits for a subscriber. Callable from any thread or executor.
    pub fn publish(&self, frame: Arc<T>) -> u64 {
        let seq = self.seq.fetch_add(1, Ordering::Relaxed) + 1;
        let trace = TraceContext::new_root();
        let _span = tracing::info_span!(
            "cb.frame",
            uri = %self.uri,
            seq,
            trace_id = %trace.trace_hex()
        )
        .entered();
        let stamped = Stamped {
            seq,
            frame,
            at: Instant::now(),
            trace,
        };
        let remote = self
            .remote
            .as_ref()
            .expect("the remote side lives until drop");
        if remote.matching.load(Ordering::Relaxed) {
            if may_block() {
                remote.put(&self.uri, seq, &*stamped.frame, trace);
            } else {
                self.pending.send_replace(Some(stamped.clone()));
            }
        }
        self.slot.send_replace(Some(stamped));
        seq
    }

    /// Frames published so far.
    pub fn published(&self) -> u64 {
        self.seq.load(Ordering::Relaxed)
    }
}

impl<T: Message> Drop for FramePublisher<T> {
    fn drop(&mut self) {
        self.pump.abort();
        if let Some(shared) = self.registry.upgrade() {
            registry(&shared).frames.remove(&self.uri.frame_key());
        }
        if let Some(remote) = self.remote.take() {
            off_async(move || drop(remote));
        }
    }
}

/// A subscription to a frame stream: the latest frame, and how many this subscriber skipped.
pub struct FrameStream<T: Message> {
    uri: Uri,
    rx: watch::Receiver<Option<Stamped<T>>>,
    last_seq: Option<u64>,
    skipped: u64,
    bad: Arc<AtomicU64>,
    local: bool,
    /// The Zenoh subscriber of a stream from elsewhere (dropped off async code).
    subscriber: Option<zenoh::pubsub::Subscriber<()>>,
}

impl<T: Message> std::fmt::Debug for FrameStream<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameStream")
            .field("uri", &self.uri)
            .field("local", &self.local)
            .finish()
    }
}

impl<T: Message> FrameStream<T> {
    pub fn uri(&self) -> &Uri {
        &self.uri
    }

    /// Whether the publisher is in this node (frames shared, not decoded).
    pub fn is_local(&self) -> bool {
        self.local
    }

    /// Waits for a frame this subscriber has not taken; `false` once the stream has closed (a
    /// publisher of this node dropped). A stream from elsewhere stays open while subscribed: a
    /// publisher that restarts is picked up.
    pub async fn changed(&mut self) -> bool {
        self.rx.changed().await.is_ok()
    }

    /// The latest frame's sequence number, without taking it.
    pub fn peek(&self) -> Option<u64> {
        self.rx.borrow().as_ref().map(|s| s.seq)
    }

    /// Whether a frame has arrived that [`latest`](Self::latest) has not taken.
    pub fn has_changed(&self) -> bool {
        self.rx.has_changed().unwrap_or(false)
    }

    /// The latest frame (`None` before the first), marking it taken.
    pub fn latest(&mut self) -> Option<Stamped<T>> {
        let latest = self.rx.borrow_and_update().clone()?;
        match self.last_seq {
            // A publisher that restarted counts from 1 again: nothing was skipped.
            Some(last) if latest.seq > last => self.skipped += latest.seq - last - 1,
            _ => {}
        }
        self.last_seq = Some(latest.seq);
        Some(latest)
    }

    /// Frames published that this subscriber never took (it was slower than the stream).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Frames from elsewhere that did not decode or were refused, and were dropped.
    pub fn bad(&self) -> u64 {
        self.bad.load(Ordering::Relaxed)
    }

    /// Whether the stream has closed (see [`changed`](Self::changed)).
    pub fn is_closed(&self) -> bool {
        self.rx.has_changed().is_err()
    }
}

impl<T: Message> Drop for FrameStream<T> {
    fn drop(&mut self) {
        // A stream of this node has no Zenoh subscriber to let go.
        if let Some(subscriber) = self.subscriber.take() {
            off_async(move || drop(subscriber));
        }
    }
}

type Handler<T> = dyn Fn(T) -> Result<(), Refused> + Send + Sync;

/// What an inbox counts.
#[derive(Debug, Default)]
struct Counts {
    taken: AtomicU64,
    refused: AtomicU64,
}

/// Where commands are taken (see the module documentation). Dropping it stops taking them.
pub struct CommandInbox {
    uri: Uri,
    counts: Arc<Counts>,
    registry: Weak<Mutex<Registry>>,
    subscriber: Option<zenoh::pubsub::Subscriber<()>>,
}

uri_debug!(CommandInbox);

impl CommandInbox {
    pub fn uri(&self) -> &Uri {
        &self.uri
    }

    /// Commands the handler took.
    pub fn taken(&self) -> u64 {
        self.counts.taken.load(Ordering::Relaxed)
    }

    /// Commands that did not decode or that the handler refused.
    pub fn refused(&self) -> u64 {
        self.counts.refused.load(Ordering::Relaxed)
    }
}

impl Drop for CommandInbox {
    fn drop(&mut self) {
        if let Some(shared) = self.registry.upgrade() {
            registry(&shared).inboxes.remove(&self.uri.command_key());
        }
        // A stream of this node has no Zenoh subscriber to let go.
        if let Some(subscriber) = self.subscriber.take() {
            off_async(move || drop(subscriber));
        }
    }
}

/// An inbox as this node's senders reach it.
struct Inbox<T> {
    handler: Box<Handler<T>>,
    counts: Arc<Counts>,
}

impl<T> Inbox<T> {
    fn take(&self, uri: &Uri, value: T, trace: TraceContext) {
        let _span = tracing::info_span!(
            "cb.command",
            uri = %uri,
            trace_id = %trace.trace_hex()
        )
        .entered();
        match (self.handler)(value) {
            Ok(()) => {
                self.counts.taken.fetch_add(1, Ordering::Relaxed);
            }
            Err(reason) => {
                self.counts.refused.fetch_add(1, Ordering::Relaxed);
                tracing::debug!(%uri, "refused a command: {reason}");
            }
        }
    }
}

/// Sends commands to one inbox, wherever it is.
pub struct CommandSender<T: Message> {
    uri: Uri,
    key: String,
    seq: AtomicU64,
    registry: Weak<Mutex<Registry>>,
    /// For puts to an inbox elsewhere (taken only by `drop`, which lets it go off async code).
    session: Option<zenoh::Session>,
    _type: std::marker::PhantomData<fn(T)>,
}

uri_debug!(CommandSender<T>);

impl<T: Message> CommandSender<T> {
    pub fn uri(&self) -> &Uri {
        &self.uri
    }

    /// Sends `command`: to the handler directly when this node takes it, else put over Zenoh
    /// from this thread (a put has no reply and never waits for the receiver: under congestion
    /// Zenoh drops it, and the next cycle's command supersedes it; lost or refused commands are
    /// the receiver's to count). Commands from one thread arrive in the order sent.
    pub fn send(&self, command: T) -> Result<(), NodeError> {
        self.send_traced(command, TraceContext::new_root())
    }

    /// [`send`](Self::send) within an existing trace (a law's cycle): the command carries
    /// `trace` to the inbox.
    pub fn send_traced(&self, command: T, trace: TraceContext) -> Result<(), NodeError> {
        use zenoh::Wait;
        let seq = self.seq.fetch_add(1, Ordering::Relaxed) + 1;
        let local = self
            .registry
            .upgrade()
            .and_then(|shared| registry(&shared).inboxes.get(&self.key).cloned());
        if let Some(inbox) = local {
            let inbox = inbox
                .downcast::<Inbox<T>>()
                .map_err(|_| wrong_type(&self.uri))?;
            inbox.take(&self.uri, command, trace);
            return Ok(());
        }
        let session = self.session.as_ref().ok_or(NodeError::Closed)?;
        // A put is synchronous in Zenoh (its `await` is a ready future): it is made here, on any
        // thread or executor, a current-thread one included, and never blocks on the receiver.
        session
            .put(&self.key, wire::encode_envelope(seq, &command.to_wire()))
            .attachment(trace.to_traceparent())
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .express(true)
            .wait()
            .map_err(zerr)
    }
}

impl<T: Message> Drop for CommandSender<T> {
    fn drop(&mut self) {
        // The last handle on a session closes it, which may not happen on a current-thread
        // runtime.
        let session = self.session.take();
        off_async(move || drop(session));
    }
}

fn wrong_type(uri: &Uri) -> NodeError {
    NodeError::WrongMessage(uri.clone())
}

impl Node {
    /// Publishes a frame stream at `<uri>/@frame` for a service of this node. Blocks until it is
    /// declared (call it from synchronous code, as [`serve`](Node::serve)).
    pub fn publish_frames<T: Message>(&self, uri: &Uri) -> Result<FramePublisher<T>, NodeError> {
        let key = uri.frame_key();
        let slot: Arc<Slot<T>> = Arc::new(watch::Sender::new(None));
        {
            let mut reg = registry(&self.frames);
            if reg.frames.contains_key(&key) {
                return Err(NodeError::Taken(uri.clone()));
            }
            reg.frames.insert(key.clone(), Arc::clone(&slot) as _);
        }
        let session = self.zenoh().clone();
        let pending: Slot<T> = watch::Sender::new(None);
        let (rx, from) = (pending.subscribe(), uri.clone());
        let declared = self.block(async move {
            let publisher = session
                .declare_publisher(key)
                .congestion_control(zenoh::qos::CongestionControl::Drop)
                .express(true)
                .await?;
            let matching = Arc::new(AtomicBool::new(false));
            let flag = Arc::clone(&matching);
            let listener = publisher
                .matching_listener()
                .callback(move |s| flag.store(s.matching(), Ordering::Relaxed))
                .await?;
            let remote = Arc::new(Remote {
                publisher,
                matching,
                _listener: listener,
            });
            let pump = tokio::spawn(pump(rx, Arc::clone(&remote), from));
            Ok::<_, zenoh::Error>((remote, pump))
        });
        let (remote, pump) = self.declared(declared, |r| {
            r.frames.remove(&uri.frame_key());
        })?;
        Ok(FramePublisher {
            uri: uri.clone(),
            slot,
            seq: AtomicU64::new(0),
            registry: Arc::downgrade(&self.frames),
            remote: Some(remote),
            pending,
            pump,
        })
    }

    /// Subscribes to the frame stream of the service at `uri`: shared with its publisher when
    /// this node publishes it, over Zenoh otherwise.
    pub async fn subscribe_frames<T: Message>(
        &self,
        uri: &Uri,
    ) -> Result<FrameStream<T>, NodeError> {
        let key = uri.frame_key();
        let local = registry(&self.frames).frames.get(&key).cloned();
        let bad = Arc::new(AtomicU64::new(0));
        if let Some(slot) = local {
            let slot = slot.downcast::<Slot<T>>().map_err(|_| wrong_type(uri))?;
            return Ok(FrameStream {
                uri: uri.clone(),
                rx: slot.subscribe(),
                last_seq: None,
                skipped: 0,
                bad,
                local: true,
                subscriber: None,
            });
        }
        let (tx, rx) = watch::channel(None);
        let session = self.zenoh().clone();
        let counted = Arc::clone(&bad);
        let from = uri.clone();
        let subscriber = self
            .on_runtime(async move {
                session
                    .declare_subscriber(key)
                    .callback(move |sample| match decode::<T>(&sample) {
                        Ok((seq, frame)) => {
                            tx.send_replace(Some(Stamped {
                                seq,
                                frame: Arc::new(frame),
                                at: Instant::now(),
                                trace: trace_of(&sample).unwrap_or_else(TraceContext::new_root),
                            }));
                        }
                        Err(e) => {
                            counted.fetch_add(1, Ordering::Relaxed);
                            tracing::debug!(uri = %from, "dropped a frame: {e}");
                        }
                    })
                    .await
            })
            .await?
            .map_err(zerr)?;
        Ok(FrameStream {
            uri: uri.clone(),
            rx,
            last_seq: None,
            skipped: 0,
            bad,
            local: false,
            subscriber: Some(subscriber),
        })
    }

    /// Takes commands put to `<uri>/@command` with `handler`, from this node (directly, typed)
    /// and from elsewhere (decoded); see the module documentation. Blocks until it is declared.
    pub fn receive_commands<T: Message>(
        &self,
        uri: &Uri,
        handler: impl Fn(T) -> Result<(), Refused> + Send + Sync + 'static,
    ) -> Result<CommandInbox, NodeError> {
        let key = uri.command_key();
        let counts = Arc::new(Counts::default());
        let inbox = Arc::new(Inbox {
            handler: Box::new(handler) as Box<Handler<T>>,
            counts: Arc::clone(&counts),
        });
        {
            let mut reg = registry(&self.frames);
            if reg.inboxes.contains_key(&key) {
                return Err(NodeError::Taken(uri.clone()));
            }
            reg.inboxes.insert(key.clone(), Arc::clone(&inbox) as _);
        }
        let session = self.zenoh().clone();
        let from = uri.clone();
        let remote = Arc::clone(&inbox);
        let declared = self.block(async move {
            session
                .declare_subscriber(key)
                .callback(move |sample| match decode::<T>(&sample) {
                    Ok((_, command)) => remote.take(
                        &from,
                        command,
                        trace_of(&sample).unwrap_or_else(TraceContext::new_root),
                    ),
                    Err(e) => {
                        remote.counts.refused.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(uri = %from, "refused a command: {e}");
                    }
                })
                .await
        });
        let subscriber = self.declared(declared, |r| {
            r.inboxes.remove(&uri.command_key());
        })?;
        Ok(CommandInbox {
            uri: uri.clone(),
            counts,
            registry: Arc::downgrade(&self.frames),
            subscriber: Some(subscriber),
        })
    }

    /// What was declared on the session, or the error after `unregister` took back the
    /// registry entry made for it.
    fn declared<D>(
        &self,
        declared: Result<Result<D, zenoh::Error>, NodeError>,
        unregister: impl FnOnce(&mut Registry),
    ) -> Result<D, NodeError> {
        let declared = declared.and_then(|r| r.map_err(zerr));
        if declared.is_err() {
            unregister(&mut registry(&self.frames));
        }
        declared
    }

    /// A sender of commands to the inbox at `uri`, wherever it is.
    pub fn command_sender<T: Message>(&self, uri: &Uri) -> CommandSender<T> {
        CommandSender {
            uri: uri.clone(),
            key: uri.command_key(),
            seq: AtomicU64::new(0),
            registry: Arc::downgrade(&self.frames),
            session: Some(self.zenoh().clone()),
            _type: std::marker::PhantomData,
        }
    }
}

/// Encodes and puts the frames published where blocking is not allowed; a frame published
/// while the last one is still being sent is skipped for the network, never queued.
async fn pump<T: Message>(
    mut rx: watch::Receiver<Option<Stamped<T>>>,
    remote: Arc<Remote>,
    uri: Uri,
) {
    while rx.changed().await.is_ok() {
        let Some(latest) = rx.borrow_and_update().clone() else {
            continue;
        };
        let Some(bytes) = Remote::encode(&uri, latest.seq, &*latest.frame) else {
            continue;
        };
        let put = remote
            .publisher
            .put(bytes)
            .attachment(latest.trace.to_traceparent());
        if let Err(e) = put.await {
            tracing::warn!(%uri, "cannot publish a frame: {e}");
        }
    }
}
