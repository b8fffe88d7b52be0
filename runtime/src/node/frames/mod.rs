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
//!
//! Modules: `publisher` ([`FramePublisher`] and its network side, a Zenoh publisher for each
//! form), `stream` ([`FrameStream`], and a node's one subscription to a stream from elsewhere),
//! `command` ([`CommandInbox`], [`CommandSender`]), `packing` (the [`Packing`] trait and the
//! packed frame's header); here, what they share: [`Message`], [`Refused`], [`Stamped`] and the
//! node's registry of what it publishes and takes.

use std::any::Any;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError, Weak};
use std::time::Instant;

use serde::Serialize;
use serde::de::DeserializeOwned;
use tokio::sync::watch;

use super::{Node, NodeError, zerr};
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

mod command;
mod packing;
mod publisher;
mod stream;

pub use command::{CommandInbox, CommandSender};
pub use packing::{PACKED_MAGIC, Packing, Unpacked, pack_frame, unpack_frame, unpack_frame_into};
pub use publisher::FramePublisher;
pub use stream::FrameStream;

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
pub(super) fn decode<T: Message>(sample: &zenoh::sample::Sample) -> Result<(u64, T), Refused> {
    let bytes = sample.payload().to_bytes();
    let (seq, wire) = wire::decode_envelope::<T::Wire>(&bytes).map_err(Refused::new)?;
    Ok((seq, T::from_wire(wire)?))
}

/// The trace context in a sample's attachment, if it carries one.
pub(super) fn trace_of(sample: &zenoh::sample::Sample) -> Option<TraceContext> {
    let text = sample.attachment()?.try_to_string().ok()?;
    TraceContext::parse(&text)
}

pub(super) type Slot<T> = watch::Sender<Option<Stamped<T>>>;

/// What this node publishes and takes, by key, for the in-process path.
#[derive(Default)]
pub(super) struct Registry {
    pub(super) frames: HashMap<String, Arc<dyn Any + Send + Sync>>,
    pub(super) inboxes: HashMap<String, Arc<dyn Any + Send + Sync>>,
    /// This node's subscriptions to frame streams from elsewhere, by frame key.
    pub(super) feeds: HashMap<String, Weak<dyn Any + Send + Sync>>,
}

pub(super) type Shared = Arc<Mutex<Registry>>;

pub(super) fn registry(shared: &Shared) -> std::sync::MutexGuard<'_, Registry> {
    shared.lock().unwrap_or_else(PoisonError::into_inner)
}

pub(super) fn wrong_type(uri: &Uri) -> NodeError {
    NodeError::WrongMessage(uri.clone())
}

impl Node {
    /// What was declared on the session, or the error after `unregister` took back the
    /// registry entry made for it.
    pub(super) fn declared<D>(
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
}
