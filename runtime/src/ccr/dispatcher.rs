//! Dispatcher queues: tasks run on a fixed number of workers, with an overload policy.

use std::collections::VecDeque;
use std::fmt;
use std::future::Future;
use std::num::NonZeroUsize;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use tokio::runtime::Handle;
use tokio::sync::Notify;
use tokio::task::JoinHandle;

use super::Port;

/// What a handler returns: a failure is reported, never propagated into the dispatcher.
pub type HandlerResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

type Task = Pin<Box<dyn Future<Output = HandlerResult> + Send>>;

/// What a queue does when tasks arrive faster than its workers finish them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Policy {
    /// Queue every task.
    Unconstrained,
    /// Keep at most `depth` waiting tasks; a new task pushes out the oldest waiting one (the
    /// freshest sensor data wins). Each discard is counted.
    Discard { depth: NonZeroUsize },
    /// Keep at most `depth` waiting tasks; a poster waits until there is room (backpressure).
    Throttle { depth: NonZeroUsize },
}

/// A task that failed: returned an error or panicked.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Failure {
    pub queue: String,
    pub message: String,
    pub panicked: bool,
}

/// What became of an enqueued task.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Enqueued {
    Accepted,
    /// Accepted, and the oldest waiting task was discarded to make room.
    DiscardedOldest,
}

struct Shared {
    name: String,
    policy: Policy,
    tasks: Mutex<VecDeque<Task>>,
    ready: Notify,
    space: Notify,
    errors: Port<Failure>,
    discarded: AtomicU64,
    failed: AtomicU64,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, VecDeque<Task>> {
        self.tasks.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn report(&self, message: String, panicked: bool) {
        self.failed.fetch_add(1, Ordering::Relaxed);
        tracing::error!(queue = %self.name, panicked, "handler failed: {message}");
        self.errors.post(Failure {
            queue: self.name.clone(),
            message,
            panicked,
        });
    }
}

/// Stops the workers when the last handle on the queue is dropped.
struct Owner {
    shared: Arc<Shared>,
    runtime: Handle,
    workers: Vec<JoinHandle<()>>,
}

impl Drop for Owner {
    fn drop(&mut self) {
        for w in &self.workers {
            w.abort();
        }
    }
}

/// A queue of tasks run by `workers` worker tasks on a Tokio runtime. Cloning gives another handle;
/// the workers stop when the last handle is dropped (tasks still waiting are dropped with them).
#[derive(Clone)]
pub struct DispatcherQueue {
    owner: Arc<Owner>,
}

impl fmt::Debug for DispatcherQueue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = &self.owner.shared;
        f.debug_struct("DispatcherQueue")
            .field("name", &s.name)
            .field("policy", &s.policy)
            .field("waiting", &self.waiting())
            .finish()
    }
}

impl DispatcherQueue {
    /// A queue named `name` (for reports and traces) whose workers run on `runtime`.
    pub fn new(
        name: impl Into<String>,
        policy: Policy,
        workers: NonZeroUsize,
        runtime: &Handle,
    ) -> Self {
        let shared = Arc::new(Shared {
            name: name.into(),
            policy,
            tasks: Mutex::new(VecDeque::new()),
            ready: Notify::new(),
            space: Notify::new(),
            errors: Port::new(),
            discarded: AtomicU64::new(0),
            failed: AtomicU64::new(0),
        });
        let workers = (0..workers.get())
            .map(|_| runtime.spawn(work(Arc::clone(&shared), runtime.clone())))
            .collect();
        Self {
            owner: Arc::new(Owner {
                shared,
                runtime: runtime.clone(),
                workers,
            }),
        }
    }

    pub fn name(&self) -> &str {
        &self.owner.shared.name
    }

    /// The runtime the workers (and the arbiters attached to this queue) run on.
    pub fn runtime(&self) -> &Handle {
        &self.owner.runtime
    }

    /// Failures of this queue's tasks.
    pub fn errors(&self) -> &Port<Failure> {
        &self.owner.shared.errors
    }

    /// Tasks waiting for a worker.
    pub fn waiting(&self) -> usize {
        self.owner.shared.lock().len()
    }

    /// Tasks discarded by the [`Policy::Discard`] policy so far.
    pub fn discarded(&self) -> u64 {
        self.owner.shared.discarded.load(Ordering::Relaxed)
    }

    /// Tasks that failed so far.
    pub fn failed(&self) -> u64 {
        self.owner.shared.failed.load(Ordering::Relaxed)
    }

    /// Queues a task; under [`Policy::Throttle`] waits for room first.
    pub async fn enqueue(
        &self,
        task: impl Future<Output = HandlerResult> + Send + 'static,
    ) -> Enqueued {
        let shared = &self.owner.shared;
        let mut task: Option<Task> = Some(Box::pin(task));
        let outcome = loop {
            let room = shared.space.notified();
            tokio::pin!(room);
            room.as_mut().enable();
            let placed = {
                let mut tasks = shared.lock();
                let full = |depth: NonZeroUsize| tasks.len() >= depth.get();
                match shared.policy {
                    Policy::Throttle { depth } if full(depth) => None,
                    Policy::Discard { depth } if full(depth) => {
                        tasks.pop_front();
                        tasks.extend(task.take());
                        shared.discarded.fetch_add(1, Ordering::Relaxed);
                        Some(Enqueued::DiscardedOldest)
                    }
                    _ => {
                        tasks.extend(task.take());
                        Some(Enqueued::Accepted)
                    }
                }
            };
            match placed {
                Some(outcome) => break outcome,
                None => room.await,
            }
        };
        shared.ready.notify_one();
        outcome
    }
}

async fn work(shared: Arc<Shared>, runtime: Handle) {
    loop {
        let ready = shared.ready.notified();
        tokio::pin!(ready);
        ready.as_mut().enable();
        let next = shared.lock().pop_front();
        let Some(task) = next else {
            ready.await;
            continue;
        };
        shared.space.notify_one();
        // Run each task as its own Tokio task so that a panic is caught at its join handle and
        // the worker lives on.
        match runtime.spawn(task).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => shared.report(e.to_string(), false),
            Err(join) if join.is_panic() => {
                let payload = join.into_panic();
                let message = payload
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "a handler panicked".to_string());
                shared.report(message, true);
            }
            Err(_) => {} // cancelled: the runtime is shutting down
        }
    }
}
