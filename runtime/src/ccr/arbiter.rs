//! Arbiters: take messages from ports and run handlers for them on a dispatcher queue.

use std::future::Future;

use tokio::task::JoinHandle;

use super::{DispatcherQueue, HandlerResult, Port};

/// A running arbiter. It stops taking messages when stopped or dropped; a message it already
/// took stays with its handler (under a throttling queue, a message taken while the arbiter waits
/// for room is dropped with the arbiter).
#[derive(Debug)]
pub struct Arbiter {
    task: JoinHandle<()>,
}

impl Arbiter {
    fn spawn(queue: &DispatcherQueue, body: impl Future<Output = ()> + Send + 'static) -> Self {
        Self {
            task: queue.runtime().spawn(body),
        }
    }

    /// Whether a one-shot arbiter has fired and handed its message on.
    pub fn is_finished(&self) -> bool {
        self.task.is_finished()
    }

    /// Waits until a one-shot arbiter has fired and queued its handler.
    pub async fn fired(mut self) {
        let _ = (&mut self.task).await;
    }

    pub fn stop(self) {}
}

impl Drop for Arbiter {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// Receives messages from `port`: one (`persistent = false`) or every one, in order.
pub fn receive<T, F, Fut>(
    queue: &DispatcherQueue,
    port: &Port<T>,
    persistent: bool,
    handler: F,
) -> Arbiter
where
    T: Send + 'static,
    F: Fn(T) -> Fut + Send + Sync + 'static,
    Fut: Future<Output = HandlerResult> + Send + 'static,
{
    receive_where(queue, port, persistent, |_| true, handler)
}

/// Receives the messages of `port` that satisfy `pred`; the others stay in the port, in order.
pub fn receive_where<T, P, F, Fut>(
    queue: &DispatcherQueue,
    port: &Port<T>,
    persistent: bool,
    pred: P,
    handler: F,
) -> Arbiter
where
    T: Send + 'static,
    P: Fn(&T) -> bool + Send + Sync + 'static,
    F: Fn(T) -> Fut + Send + Sync + 'static,
    Fut: Future<Output = HandlerResult> + Send + 'static,
{
    let (q, port) = (queue.clone(), port.clone());
    Arbiter::spawn(queue, async move {
        loop {
            let item = port.take_where(&pred).await;
            q.enqueue(handler(item)).await;
            if !persistent {
                return;
            }
        }
    })
}

/// One message from either port, whichever comes first; the other port keeps its messages. When
/// both already hold one, `a` wins.
pub fn choice<A, B, FA, FB, FutA, FutB>(
    queue: &DispatcherQueue,
    a: &Port<A>,
    on_a: FA,
    b: &Port<B>,
    on_b: FB,
) -> Arbiter
where
    A: Send + 'static,
    B: Send + 'static,
    FA: FnOnce(A) -> FutA + Send + 'static,
    FB: FnOnce(B) -> FutB + Send + 'static,
    FutA: Future<Output = HandlerResult> + Send + 'static,
    FutB: Future<Output = HandlerResult> + Send + 'static,
{
    let (q, a, b) = (queue.clone(), a.clone(), b.clone());
    Arbiter::spawn(queue, async move {
        tokio::select! {
            biased;
            item = a.take() => { q.enqueue(on_a(item)).await; }
            item = b.take() => { q.enqueue(on_b(item)).await; }
        }
    })
}

/// Takes one message from each of two ports, atomically: neither is taken until both are there.
/// `None` when `a` and `b` are the same port (a join needs two).
pub fn join<A, B, F, Fut>(
    queue: &DispatcherQueue,
    a: &Port<A>,
    b: &Port<B>,
    persistent: bool,
    handler: F,
) -> Option<Arbiter>
where
    A: Send + 'static,
    B: Send + 'static,
    F: Fn(A, B) -> Fut + Send + Sync + 'static,
    Fut: Future<Output = HandlerResult> + Send + 'static,
{
    if a.id() == b.id() {
        return None;
    }
    let (q, a, b) = (queue.clone(), a.clone(), b.clone());
    Some(Arbiter::spawn(queue, async move {
        loop {
            let (x, y) = take_both(&a, &b).await;
            q.enqueue(handler(x, y)).await;
            if !persistent {
                return;
            }
        }
    }))
}

fn try_take_both<A, B>(a: &Port<A>, b: &Port<B>) -> Option<(A, B)> {
    // Lock in id order, so two joins over the same ports cannot deadlock.
    let (mut qa, mut qb);
    if a.id() < b.id() {
        qa = a.lock();
        qb = b.lock();
    } else {
        qb = b.lock();
        qa = a.lock();
    }
    if qa.is_empty() || qb.is_empty() {
        return None;
    }
    Some((qa.pop_front()?, qb.pop_front()?))
}

async fn take_both<A, B>(a: &Port<A>, b: &Port<B>) -> (A, B) {
    loop {
        let na = a.posted().notified();
        let nb = b.posted().notified();
        tokio::pin!(na, nb);
        na.as_mut().enable();
        nb.as_mut().enable();
        if let Some(pair) = try_take_both(a, b) {
            return pair;
        }
        tokio::select! {
            _ = &mut na => {}
            _ = &mut nb => {}
        }
    }
}

/// Takes `n` messages from `port` together, none until all `n` are there.
pub fn receive_n<T, F, Fut>(
    queue: &DispatcherQueue,
    port: &Port<T>,
    n: usize,
    persistent: bool,
    handler: F,
) -> Arbiter
where
    T: Send + 'static,
    F: Fn(Vec<T>) -> Fut + Send + Sync + 'static,
    Fut: Future<Output = HandlerResult> + Send + 'static,
{
    let (q, port) = (queue.clone(), port.clone());
    Arbiter::spawn(queue, async move {
        loop {
            let items = port.take_n(n).await;
            q.enqueue(handler(items)).await;
            if !persistent {
                return;
            }
        }
    })
}
