//! Ports: FIFO message queues with atomic, cancel-safe takes.

use std::collections::VecDeque;
use std::fmt;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use tokio::sync::Notify;

static NEXT_ID: AtomicU64 = AtomicU64::new(0);

struct Inner<T> {
    id: u64,
    queue: Mutex<VecDeque<T>>,
    posted: Notify,
}

/// A queue of messages of type `T`. Cloning gives another handle on the same port.
pub struct Port<T> {
    inner: Arc<Inner<T>>,
}

impl<T> Clone for Port<T> {
    fn clone(&self) -> Self {
        Self {
            inner: Arc::clone(&self.inner),
        }
    }
}

impl<T> Default for Port<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T> fmt::Debug for Port<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Port")
            .field("id", &self.inner.id)
            .field("queued", &self.len())
            .finish()
    }
}

impl<T> Port<T> {
    pub fn new() -> Self {
        Self {
            inner: Arc::new(Inner {
                id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
                queue: Mutex::new(VecDeque::new()),
                posted: Notify::new(),
            }),
        }
    }

    /// A process-unique identity (two handles on one port share it).
    pub fn id(&self) -> u64 {
        self.inner.id
    }

    /// The queue, locked. No lock is held across an await, and a panic while holding it cannot
    /// leave the queue half-changed (every change is one `VecDeque` call), so poisoning is ignored.
    pub(crate) fn lock(&self) -> MutexGuard<'_, VecDeque<T>> {
        self.inner
            .queue
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
    }

    /// Appends a message and wakes the arbiters waiting on this port.
    pub fn post(&self, item: T) {
        self.lock().push_back(item);
        self.inner.posted.notify_waiters();
    }

    pub fn len(&self) -> usize {
        self.lock().len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Takes the oldest message, if any.
    pub fn try_take(&self) -> Option<T> {
        self.lock().pop_front()
    }

    /// Takes the oldest message that satisfies `pred`, leaving the others in order.
    pub fn try_take_where(&self, pred: impl Fn(&T) -> bool) -> Option<T> {
        let mut queue = self.lock();
        let index = queue.iter().position(pred)?;
        queue.remove(index)
    }

    /// Takes `n` messages if at least `n` are queued, else none.
    pub fn try_take_n(&self, n: usize) -> Option<Vec<T>> {
        let mut queue = self.lock();
        (queue.len() >= n).then(|| queue.drain(..n).collect())
    }

    /// Waits until `attempt` succeeds. `attempt` runs under no await, right after a fresh
    /// registration for wake-ups, so no post is missed and dropping the future takes nothing.
    pub(crate) async fn wait_for<R>(&self, mut attempt: impl FnMut() -> Option<R>) -> R {
        loop {
            let notified = self.inner.posted.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            if let Some(r) = attempt() {
                return r;
            }
            notified.await;
        }
    }

    /// Waits for the oldest message.
    pub async fn take(&self) -> T {
        self.wait_for(|| self.try_take()).await
    }

    /// Waits for the oldest message that satisfies `pred`.
    pub async fn take_where(&self, pred: impl Fn(&T) -> bool) -> T {
        self.wait_for(|| self.try_take_where(&pred)).await
    }

    /// Waits until `n` messages are queued, then takes them together.
    pub async fn take_n(&self, n: usize) -> Vec<T> {
        self.wait_for(|| self.try_take_n(n)).await
    }

    pub(crate) fn posted(&self) -> &Notify {
        &self.inner.posted
    }
}
