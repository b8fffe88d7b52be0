//! Frames and commands: typed streams between services, encoded only at a process's boundary.
//!
//! A **frame stream** is one publisher's latest value, sent as often as it changes (a robot's
//! state once per control step) on `<uri>/@frame`. A subscriber in the same node shares the
//! publisher's values (an `Arc`, never encoded); one elsewhere gets them over Zenoh, decoded
//! once on arrival for all the node's subscribers of that stream. Every subscriber sees the
//! latest frame and no queue: a slow one skips frames (counted from the gaps in their sequence
//! numbers) and never holds the publisher up.
//!
//! A **command inbox** takes values put on `<uri>/@command` (an effector's position targets). A
//! sender in the same node calls the inbox's handler directly with the typed value; one
//! elsewhere puts the encoded value over Zenoh. A put has no reply: a value that does not decode,
//! or that the handler refuses, is counted and logged, and the inbox goes on taking commands.
//!
//! On the wire both are envelopes `{"v": 1, "seq": n, "state": <value>}` (see
//! [`wire::encode_envelope`]). A frame type may also have a **packed** form (see [`Packing`]):
//! its publisher then also puts each frame packed on `<uri>/@frame/packed`, and a subscriber in
//! another process reads that stream instead of the JSON one. Each form is encoded only while
//! someone elsewhere subscribes to it.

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
    /// How a frame stream of this type is packed for other processes; [`Unpacked`] for one
    /// that goes as JSON only.
    type Packing: Packing<Self>;
}

/// A frame type's compact binary form, beside its JSON one: a codec that keeps what repeats
/// from frame to frame (a robot's layout of sensors and effectors), so that packing and
/// unpacking a frame is mostly copying numbers. A publisher holds one codec and a subscriber
/// another; each sees every frame of its stream in order (a subscriber: every one it gets).
///
/// On the wire a packed frame is [`PACKED_MAGIC`], its `seq` (u64, little-endian), then the
/// body [`pack`](Self::pack) writes.
pub trait Packing<T>: Default + Send + 'static {
    /// Whether the type has a packed form (false only for [`Unpacked`]).
    const PACKED: bool = true;
    /// Appends the body of `value`'s packed form to `out`.
    fn pack(&mut self, value: &T, out: &mut Vec<u8>);
    /// Checks and converts a received body; the error says what is wrong with it.
    fn unpack(&mut self, body: &[u8]) -> Result<T, Refused>;
}

/// The first bytes of every packed frame.
pub const PACKED_MAGIC: [u8; 4] = *b"cbF1";

/// The [`Packing`] of a type that has no packed form: its frames go as JSON only.
#[derive(Debug, Default)]
pub struct Unpacked;

impl<T> Packing<T> for Unpacked {
    const PACKED: bool = false;
    fn pack(&mut self, _: &T, _: &mut Vec<u8>) {}
    fn unpack(&mut self, _: &[u8]) -> Result<T, Refused> {
        Err(Refused::new("this stream has no packed form"))
    }
}

/// A packed frame's `seq` and body, or why the bytes are not a packed frame.
fn split_packed(bytes: &[u8]) -> Result<(u64, &[u8]), Refused> {
    if bytes.len() > wire::MAX_PAYLOAD {
        return Err(Refused::new(format!(
            "a packed frame is at most {} bytes, this one is {}",
            wire::MAX_PAYLOAD,
            bytes.len()
        )));
    }
    let Some((magic, rest)) = bytes.split_first_chunk::<4>() else {
        return Err(Refused::new("a packed frame is too short for its header"));
    };
    if *magic != PACKED_MAGIC {
        return Err(Refused::new(format!(
            "a packed frame begins with {PACKED_MAGIC:?}, this one with {magic:?}"
        )));
    }
    let Some((seq, body)) = rest.split_first_chunk::<8>() else {
        return Err(Refused::new("a packed frame is too short for its header"));
    };
    Ok((u64::from_le_bytes(*seq), body))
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

/// A sample's packed frame unpacked and checked into `T`, with its `seq`.
fn unpack<T: Message>(
    sample: &zenoh::sample::Sample,
    codec: &Mutex<T::Packing>,
) -> Result<(u64, T), Refused> {
    let bytes = sample.payload().to_bytes();
    let (seq, body) = split_packed(&bytes)?;
    let frame = codec
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .unpack(body)?;
    Ok((seq, frame))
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
    /// This node's subscriptions to frame streams from elsewhere, by frame key.
    feeds: HashMap<String, Weak<dyn Any + Send + Sync>>,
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
    remote: Option<Arc<Remote<T>>>,
    /// Frames for the pump, from callers that may not block (a current-thread runtime).
    pending: Slot<T>,
    pump: tokio::task::JoinHandle<()>,
}

/// A frame stream's network side: a Zenoh publisher for each form (JSON, and packed if the type
/// has a packed form), each with whether anyone elsewhere subscribes to it.
struct Remote<T: Message> {
    json: Outlet,
    packed: Option<Outlet>,
    codec: Mutex<T::Packing>,
}

/// One form's Zenoh publisher.
struct Outlet {
    publisher: zenoh::pubsub::Publisher<'static>,
    matching: Arc<AtomicBool>,
    _listener: zenoh::matching::MatchingListener<()>,
}

impl Outlet {
    async fn declare(session: &zenoh::Session, key: String) -> Result<Self, zenoh::Error> {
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
        Ok(Self {
            publisher,
            matching,
            _listener: listener,
        })
    }

    fn matching(&self) -> bool {
        self.matching.load(Ordering::Relaxed)
    }
}

impl<T: Message> Remote<T> {
    /// Whether anyone elsewhere subscribes to either form.
    fn matching(&self) -> bool {
        self.json.matching() || self.packed.as_ref().is_some_and(Outlet::matching)
    }

    /// Each form with a subscriber elsewhere, with its bytes; a form over the payload limit
    /// is logged and left out.
    fn encode(&self, uri: &Uri, seq: u64, frame: &T) -> Vec<(&Outlet, Vec<u8>)> {
        let mut forms = Vec::with_capacity(2);
        if self.json.matching() {
            forms.push((&self.json, wire::encode_envelope(seq, &frame.to_wire())));
        }
        if let Some(packed) = self.packed.as_ref().filter(|p| p.matching()) {
            let mut bytes = Vec::with_capacity(4096);
            bytes.extend_from_slice(&PACKED_MAGIC);
            bytes.extend_from_slice(&seq.to_le_bytes());
            self.codec
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .pack(frame, &mut bytes);
            forms.push((packed, bytes));
        }
        forms.retain(|(_, bytes)| {
            let fits = bytes.len() <= wire::MAX_PAYLOAD;
            if !fits {
                tracing::warn!(%uri, size = bytes.len(), "a frame is larger than the payload limit; not sent");
            }
            fits
        });
        forms
    }

    /// Encodes and puts one frame, from a caller that may block (never for long: puts drop
    /// under congestion rather than wait).
    fn put(&self, uri: &Uri, seq: u64, frame: &T, trace: TraceContext) {
        use zenoh::Wait;
        for (outlet, bytes) in self.encode(uri, seq, frame) {
            let put = outlet
                .publisher
                .put(bytes)
                .attachment(trace.to_traceparent());
            if let Err(e) = put.wait() {
                tracing::warn!(%uri, "cannot publish a frame: {e}");
            }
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
        if remote.matching() {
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
    /// The node's one subscription to a stream from elsewhere, shared by its streams of it
    /// (held, never read: it ends with the last of them).
    _feed: Option<Arc<RemoteFeed<T>>>,
}

/// A node's subscription to a frame stream published elsewhere: each frame decoded once, on
/// arrival, for every stream of it in the node. It ends when the last of them is dropped.
struct RemoteFeed<T: Message> {
    slot: Arc<Slot<T>>,
    bad: Arc<AtomicU64>,
    /// Dropped off async code.
    subscriber: Option<zenoh::pubsub::Subscriber<()>>,
}

impl<T: Message> Drop for RemoteFeed<T> {
    fn drop(&mut self) {
        if let Some(subscriber) = self.subscriber.take() {
            off_async(move || drop(subscriber));
        }
    }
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

    /// What [`changed`](Self::changed) waits for, as a future that borrows nothing (for an
    /// actor that waits for frames while it goes on taking messages): `true` once a frame
    /// arrives that this subscriber had not taken when it was made, `false` once the stream has
    /// closed. Taking nothing, it marks nothing taken.
    pub fn arrival(&self) -> impl Future<Output = bool> + Send + 'static {
        let mut rx = self.rx.clone();
        async move { rx.changed().await.is_ok() }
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
    /// The command key's publisher once the node's runtime has declared it (its routes are
    /// resolved once, not on every put); until then puts go through the session.
    publisher: Arc<std::sync::OnceLock<zenoh::pubsub::Publisher<'static>>>,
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
        let bytes = wire::encode_envelope(seq, &command.to_wire());
        // A put is synchronous in Zenoh (its `await` is a ready future): it is made here, on any
        // thread or executor, a current-thread one included, and never blocks on the receiver.
        let attachment = trace.to_traceparent();
        match self.publisher.get() {
            Some(publisher) => publisher.put(bytes).attachment(attachment).wait(),
            None => session
                .put(&self.key, bytes)
                .attachment(attachment)
                .congestion_control(zenoh::qos::CongestionControl::Drop)
                .express(true)
                .wait(),
        }
        .map_err(zerr)
    }
}

impl<T: Message> Drop for CommandSender<T> {
    fn drop(&mut self) {
        // The last handle on a session closes it, which may not happen on a current-thread
        // runtime.
        let (session, publisher) = (self.session.take(), Arc::clone(&self.publisher));
        off_async(move || drop((publisher, session)));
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
        let packed_key = T::Packing::PACKED.then(|| uri.packed_frame_key());
        let declared = self.block(async move {
            let json = Outlet::declare(&session, key).await?;
            let packed = match packed_key {
                Some(key) => Some(Outlet::declare(&session, key).await?),
                None => None,
            };
            let remote = Arc::new(Remote {
                json,
                packed,
                codec: Mutex::new(T::Packing::default()),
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
                _feed: None,
            });
        }
        let shared = registry(&self.frames)
            .feeds
            .get(&key)
            .and_then(Weak::upgrade)
            .map(|feed| feed.downcast::<RemoteFeed<T>>());
        match shared {
            Some(Ok(feed)) => return Ok(Self::remote_stream(uri, feed)),
            Some(Err(_)) => return Err(wrong_type(uri)),
            None => {}
        }
        let slot: Arc<Slot<T>> = Arc::new(watch::Sender::new(None));
        let tx = Arc::clone(&slot);
        let session = self.zenoh().clone();
        let wire_key = if T::Packing::PACKED {
            uri.packed_frame_key()
        } else {
            key.clone()
        };
        let counted = Arc::clone(&bad);
        let from = uri.clone();
        let subscriber = self
            .on_runtime(async move {
                let codec = Mutex::new(T::Packing::default());
                let key = wire_key;
                session
                    .declare_subscriber(key)
                    .callback(move |sample| {
                        let decoded = if T::Packing::PACKED {
                            unpack::<T>(&sample, &codec)
                        } else {
                            decode::<T>(&sample)
                        };
                        match decoded {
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
                        }
                    })
                    .await
            })
            .await?
            .map_err(zerr)?;
        let feed = Arc::new(RemoteFeed {
            slot,
            bad,
            subscriber: Some(subscriber),
        });
        let weak = Arc::downgrade(&(Arc::clone(&feed) as Arc<dyn Any + Send + Sync>));
        let mut reg = registry(&self.frames);
        reg.feeds.retain(|_, f| f.strong_count() > 0);
        reg.feeds.insert(key, weak);
        Ok(Self::remote_stream(uri, feed))
    }

    fn remote_stream<T: Message>(uri: &Uri, feed: Arc<RemoteFeed<T>>) -> FrameStream<T> {
        FrameStream {
            uri: uri.clone(),
            rx: feed.slot.subscribe(),
            last_seq: None,
            skipped: 0,
            bad: Arc::clone(&feed.bad),
            local: false,
            _feed: Some(feed),
        }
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
        let publisher = Arc::new(std::sync::OnceLock::new());
        let (session, key, slot) = (
            self.zenoh().clone(),
            uri.command_key(),
            Arc::downgrade(&publisher),
        );
        self.spawn(async move {
            let declared = session
                .declare_publisher(key)
                .congestion_control(zenoh::qos::CongestionControl::Drop)
                .express(true)
                .await;
            match (declared, slot.upgrade()) {
                (Ok(p), Some(slot)) => {
                    let _ = slot.set(p);
                }
                (Ok(_), None) => {}
                (Err(e), _) => tracing::debug!("commands go through the session: {e}"),
            }
        });
        CommandSender {
            uri: uri.clone(),
            key: uri.command_key(),
            seq: AtomicU64::new(0),
            registry: Arc::downgrade(&self.frames),
            session: Some(self.zenoh().clone()),
            publisher,
            _type: std::marker::PhantomData,
        }
    }
}

/// Encodes and puts the frames published where blocking is not allowed; a frame published
/// while the last one is still being sent is skipped for the network, never queued.
async fn pump<T: Message>(
    mut rx: watch::Receiver<Option<Stamped<T>>>,
    remote: Arc<Remote<T>>,
    uri: Uri,
) {
    while rx.changed().await.is_ok() {
        let Some(latest) = rx.borrow_and_update().clone() else {
            continue;
        };
        for (outlet, bytes) in remote.encode(&uri, latest.seq, &*latest.frame) {
            let put = outlet
                .publisher
                .put(bytes)
                .attachment(latest.trace.to_traceparent());
            if let Err(e) = put.await {
                tracing::warn!(%uri, "cannot publish a frame: {e}");
            }
        }
    }
}
