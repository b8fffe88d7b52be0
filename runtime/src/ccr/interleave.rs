//! Interleaves: exclusive, concurrent and teardown handler groups over ports (as in CCR and DSS:
//! Get concurrent, Replace/Update exclusive, Drop teardown).

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;

use tokio::sync::{RwLock, watch};
use tokio::task::JoinHandle;

use super::{DispatcherQueue, HandlerResult, Port};

type Receiver = Box<dyn FnOnce(Context) -> Pin<Box<dyn Future<Output = ()> + Send>> + Send>;

/// What every receiver of one interleave shares.
#[derive(Clone)]
struct Context {
    queue: DispatcherQueue,
    lock: Arc<RwLock<()>>,
    ended: watch::Receiver<bool>,
    end: Arc<watch::Sender<bool>>,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Group {
    Exclusive,
    Concurrent,
    Teardown,
}

/// Builds an [`Interleave`]: add handlers per port, then [`activate`](Self::activate).
pub struct InterleaveBuilder {
    queue: DispatcherQueue,
    receivers: Vec<Receiver>,
}

impl std::fmt::Debug for InterleaveBuilder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InterleaveBuilder")
            .field("handlers", &self.receivers.len())
            .finish()
    }
}

/// A running interleave. Dropping it stops every receiver.
#[derive(Debug)]
pub struct Interleave {
    tasks: Vec<JoinHandle<()>>,
    ended: watch::Receiver<bool>,
    /// Receivers still running (each counts itself off as it returns).
    live: watch::Receiver<usize>,
}

impl Interleave {
    /// Starts building an interleave whose handlers run on `queue`.
    pub fn builder(queue: &DispatcherQueue) -> InterleaveBuilder {
        InterleaveBuilder {
            queue: queue.clone(),
            receivers: Vec::new(),
        }
    }

    /// Whether a teardown handler has run.
    pub fn is_ended(&self) -> bool {
        *self.ended.borrow()
    }

    /// Waits until a teardown handler has run.
    pub async fn ended(&mut self) {
        let _ = self.ended.wait_for(|e| *e).await;
    }

    /// Resolves once a teardown has run and every receiver has returned, so whatever is still in
    /// the ports (posted meanwhile, or put back untouched) stays there for the owner to answer;
    /// or once the interleave is dropped. Independent of `self`, for a task of the owner's.
    pub fn stopped(&self) -> impl Future<Output = ()> + Send + 'static {
        let (mut ended, mut live) = (self.ended.clone(), self.live.clone());
        async move {
            if ended.wait_for(|e| *e).await.is_ok() {
                let _ = live.wait_for(|n| *n == 0).await;
            }
        }
    }
}

impl Drop for Interleave {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

impl InterleaveBuilder {
    fn add<T, F, Fut>(mut self, group: Group, port: &Port<T>, handler: F) -> Self
    where
        T: Send + 'static,
        F: Fn(T) -> Fut + Send + Sync + 'static,
        Fut: Future<Output = HandlerResult> + Send + 'static,
    {
        let port = port.clone();
        self.receivers.push(Box::new(move |cx: Context| {
            Box::pin(async move { run(group, port, handler, cx).await })
        }));
        self
    }

    /// Handlers that run alone: no other handler of the interleave runs meanwhile.
    pub fn exclusive<T, F, Fut>(self, port: &Port<T>, handler: F) -> Self
    where
        T: Send + 'static,
        F: Fn(T) -> Fut + Send + Sync + 'static,
        Fut: Future<Output = HandlerResult> + Send + 'static,
    {
        self.add(Group::Exclusive, port, handler)
    }

    /// Handlers that run together, while no exclusive handler runs or waits.
    pub fn concurrent<T, F, Fut>(self, port: &Port<T>, handler: F) -> Self
    where
        T: Send + 'static,
        F: Fn(T) -> Fut + Send + Sync + 'static,
        Fut: Future<Output = HandlerResult> + Send + 'static,
    {
        self.add(Group::Concurrent, port, handler)
    }

    /// A handler that runs once, alone, and ends the interleave: afterwards no handler runs and
    /// later messages stay in their ports.
    pub fn teardown<T, F, Fut>(self, port: &Port<T>, handler: F) -> Self
    where
        T: Send + 'static,
        F: Fn(T) -> Fut + Send + Sync + 'static,
        Fut: Future<Output = HandlerResult> + Send + 'static,
    {
        self.add(Group::Teardown, port, handler)
    }

    pub fn activate(self) -> Interleave {
        let (end, ended) = watch::channel(false);
        let cx = Context {
            queue: self.queue.clone(),
            lock: Arc::new(RwLock::new(())),
            ended: ended.clone(),
            end: Arc::new(end),
        };
        let runtime = self.queue.runtime().clone();
        let (count, live) = watch::channel(self.receivers.len());
        let count = Arc::new(count);
        let tasks = self
            .receivers
            .into_iter()
            .map(|receiver| {
                let (run, count) = (receiver(cx.clone()), Arc::clone(&count));
                runtime.spawn(async move {
                    run.await;
                    count.send_modify(|n| *n -= 1);
                })
            })
            .collect();
        Interleave { tasks, ended, live }
    }
}

/// One port's receiver: take a message, wait for the group's turn, hand it to the queue.
async fn run<T, F, Fut>(group: Group, port: Port<T>, handler: F, mut cx: Context)
where
    T: Send + 'static,
    F: Fn(T) -> Fut + Send + Sync + 'static,
    Fut: Future<Output = HandlerResult> + Send + 'static,
{
    let handler = Arc::new(handler);
    loop {
        let item = tokio::select! {
            biased;
            _ = cx.ended.wait_for(|e| *e) => return,
            item = port.take() => item,
        };
        // Wait for the turn; if the interleave ends meanwhile, the message goes back to the front
        // of its port, untouched.
        let turn = async {
            match group {
                Group::Concurrent => Turn::Shared(Arc::clone(&cx.lock).read_owned().await),
                Group::Exclusive | Group::Teardown => {
                    Turn::Alone(Arc::clone(&cx.lock).write_owned().await)
                }
            }
        };
        let turn = tokio::select! {
            biased;
            _ = cx.ended.wait_for(|e| *e) => {
                port.lock().push_front(item);
                return;
            }
            turn = turn => turn,
        };
        let h = Arc::clone(&handler);
        if group == Group::Teardown {
            let (done, finished) = tokio::sync::oneshot::channel();
            cx.queue
                .enqueue(async move {
                    let r = h(item).await;
                    drop(turn);
                    let _ = done.send(());
                    r
                })
                .await;
            // Ended whether the teardown handler succeeded, failed or panicked (its sender drops).
            let _ = finished.await;
            let _ = cx.end.send(true);
            return;
        }
        cx.queue
            .enqueue(async move {
                let r = h(item).await;
                drop(turn);
                r
            })
            .await;
    }
}

enum Turn {
    Shared(#[allow(dead_code, reason = "held for its drop")] tokio::sync::OwnedRwLockReadGuard<()>),
    Alone(#[allow(dead_code, reason = "held for its drop")] tokio::sync::OwnedRwLockWriteGuard<()>),
}
