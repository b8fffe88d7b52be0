//! A subscription to a frame stream: shared with its publisher in this node, over Zenoh from
//! elsewhere (one subscription per node, each frame decoded once for all its streams).

use std::any::Any;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError, Weak};
use std::time::Instant;

use tokio::sync::watch;

use super::packing::Decoder;
use super::{Message, Packing, Slot, Stamped, decode, registry, trace_of, wrong_type};
use crate::node::{Node, NodeError, off_async, zerr};
use crate::wire::{TraceContext, Uri};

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
///
/// It also watches the publisher's liveliness token: when the token goes (the publisher's
/// service dropped, or its process dead and its session closed), the latest frame is cleared at
/// once, so a law reads its robot as lost without waiting for the last frame to grow stale.
/// (A client may not see the token go when the router it joined through dies; staleness
/// covers that case.)
struct RemoteFeed<T: Message> {
    slot: Arc<Slot<T>>,
    bad: Arc<AtomicU64>,
    /// Dropped off async code, both.
    subscriber: Option<zenoh::pubsub::Subscriber<()>>,
    liveliness: Option<zenoh::pubsub::Subscriber<()>>,
}

impl<T: Message> Drop for RemoteFeed<T> {
    fn drop(&mut self) {
        let subscribers = (self.subscriber.take(), self.liveliness.take());
        off_async(move || drop(subscribers));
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

impl Node {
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
                let decoder = Mutex::new(Decoder::<T>::default());
                let key = wire_key;
                session
                    .declare_subscriber(key)
                    .callback(move |sample| {
                        let mut decoder = decoder.lock().unwrap_or_else(PoisonError::into_inner);
                        let decoded = if T::Packing::PACKED {
                            decoder.unpack(&sample)
                        } else {
                            decode::<T>(&sample).map(|(seq, frame)| (seq, Arc::new(frame)))
                        };
                        match decoded {
                            Ok((seq, frame)) => {
                                let replaced = tx.send_replace(Some(Stamped {
                                    seq,
                                    frame,
                                    at: Instant::now(),
                                    trace: trace_of(&sample).unwrap_or_else(TraceContext::new_root),
                                }));
                                decoder.recycle(replaced.map(|s| s.frame));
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
        let (gone, session, live) = (Arc::clone(&slot), self.zenoh().clone(), uri.live_key());
        let liveliness = self
            .on_runtime(async move {
                session
                    .liveliness()
                    .declare_subscriber(live)
                    .callback(move |sample| {
                        if sample.kind() == zenoh::sample::SampleKind::Delete {
                            gone.send_replace(None);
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
            liveliness: Some(liveliness),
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
}
