//! Commands: an inbox that takes typed values put on `<uri>/@command`, and a sender that reaches
//! it wherever it is (directly in this node, a Zenoh put from elsewhere).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, Weak};

use super::{Message, Refused, Registry, decode, registry, trace_of, wrong_type};
use crate::node::{Node, NodeError, off_async, zerr};
use crate::wire::{self, TraceContext, Uri};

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

impl Node {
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
