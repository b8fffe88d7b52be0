//! A frame stream's publisher: the slot this node's subscribers share, and a Zenoh publisher
//! for each form, encoded only while someone elsewhere subscribes to it.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError, Weak};
use std::time::Instant;

use tokio::sync::watch;

use super::{Message, Packing, Registry, Slot, Stamped, pack_frame, registry};
use crate::node::{Node, NodeError, off_async};
use crate::wire::{self, TraceContext, Uri};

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

    /// Puts one encoded frame (a Zenoh put is synchronous: it never waits for a subscriber).
    fn put(&self, uri: &Uri, bytes: Vec<u8>, trace: TraceContext) {
        use zenoh::Wait;
        if bytes.len() > wire::MAX_PAYLOAD {
            tracing::warn!(%uri, size = bytes.len(), "a frame is larger than the payload limit; not sent");
            return;
        }
        let put = self.publisher.put(bytes).attachment(trace.to_traceparent());
        if let Err(e) = put.wait() {
            tracing::warn!(%uri, "cannot publish a frame: {e}");
        }
    }
}

impl<T: Message> Remote<T> {
    /// Whether anyone elsewhere subscribes to either form.
    fn matching(&self) -> bool {
        self.json.matching() || self.packed.as_ref().is_some_and(Outlet::matching)
    }

    /// Encodes and puts one frame in each form that has a subscriber elsewhere (a form over
    /// the payload limit is logged and left out). Never waits for long: puts drop under
    /// congestion rather than wait.
    fn put(&self, uri: &Uri, seq: u64, frame: &T, trace: TraceContext) {
        if self.json.matching() {
            let bytes = wire::encode_envelope(seq, &frame.to_wire());
            self.json.put(uri, bytes, trace);
        }
        if let Some(packed) = self.packed.as_ref().filter(|p| p.matching()) {
            let mut bytes = Vec::with_capacity(4096);
            let mut codec = self.codec.lock().unwrap_or_else(PoisonError::into_inner);
            pack_frame(seq, frame, &mut *codec, &mut bytes);
            drop(codec);
            packed.put(uri, bytes, trace);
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
}

/// Encodes and puts the frames published where blocking is not allowed (on the node's own
/// runtime, where it is); a frame published while the last one is still being sent is skipped
/// for the network, never queued.
async fn pump<T: Message>(
    mut rx: watch::Receiver<Option<Stamped<T>>>,
    remote: Arc<Remote<T>>,
    uri: Uri,
) {
    while rx.changed().await.is_ok() {
        let Some(latest) = rx.borrow_and_update().clone() else {
            continue;
        };
        remote.put(&uri, latest.seq, &*latest.frame, latest.trace);
    }
}
