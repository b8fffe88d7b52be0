use std::num::NonZeroUsize;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use tokio::runtime::Handle;
use tokio::sync::Barrier;
use tokio::time::timeout;

use super::*;

const LIMIT: Duration = Duration::from_secs(10);

fn queue(policy: Policy, workers: usize) -> DispatcherQueue {
    DispatcherQueue::new(
        "test",
        policy,
        NonZeroUsize::new(workers).unwrap(),
        &Handle::current(),
    )
}

fn n(v: usize) -> NonZeroUsize {
    NonZeroUsize::new(v).unwrap()
}

/// A port that handlers report to, and a way to await its next message under the time limit.
async fn next<T: Send + 'static>(port: &Port<T>) -> T {
    timeout(LIMIT, port.take())
        .await
        .expect("a message arrives in time")
}

/// Asserts that nothing arrives on `port` for a short while (pending, not a speed assertion).
async fn nothing<T: Send + 'static + std::fmt::Debug>(port: &Port<T>) {
    if let Ok(v) = timeout(Duration::from_millis(50), port.take()).await {
        panic!("unexpected message {v:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ports_are_fifo_and_predicates_leave_the_rest() {
    let p = Port::new();
    for i in 0..5 {
        p.post(i);
    }
    assert_eq!(p.try_take_where(|v| v % 2 == 1), Some(1));
    assert_eq!(timeout(LIMIT, p.take_where(|v| *v > 2)).await.unwrap(), 3);
    assert_eq!(p.try_take_n(4), None, "three are left: none taken");
    assert_eq!(p.len(), 3);
    assert_eq!(p.try_take_n(3), Some(vec![0, 2, 4]));
    let q = p.clone();
    let waiter = tokio::spawn(async move { q.take().await });
    tokio::task::yield_now().await;
    p.post(9);
    assert_eq!(timeout(LIMIT, waiter).await.unwrap().unwrap(), 9);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_shot_and_persistent_receives() {
    let q = queue(Policy::Unconstrained, 1);
    let (input, out) = (Port::new(), Port::new());
    let o = out.clone();
    let once = receive(&q, &input, false, move |v: i32| {
        let o = o.clone();
        async move {
            o.post(v);
            Ok(())
        }
    });
    input.post(1);
    input.post(2);
    assert_eq!(next(&out).await, 1);
    timeout(LIMIT, once.fired()).await.unwrap();
    nothing(&out).await;
    assert_eq!(input.len(), 1, "the one-shot receive took one message only");
    let o = out.clone();
    let _all = receive_where(
        &q,
        &input,
        true,
        |v: &i32| *v != 3,
        move |v| {
            let o = o.clone();
            async move {
                o.post(v);
                Ok(())
            }
        },
    );
    input.post(3);
    input.post(4);
    assert_eq!(next(&out).await, 2);
    assert_eq!(next(&out).await, 4);
    assert_eq!(
        input.try_take(),
        Some(3),
        "the predicate left 3 in the port"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn choice_fires_one_branch_and_takes_nothing_from_the_other() {
    let q = queue(Policy::Unconstrained, 1);
    let (a, b, out) = (Port::<&str>::new(), Port::<i32>::new(), Port::new());
    let (oa, ob) = (out.clone(), out.clone());
    let arbiter = choice(
        &q,
        &a,
        move |v| async move {
            oa.post(format!("a:{v}"));
            Ok(())
        },
        &b,
        move |v| async move {
            ob.post(format!("b:{v}"));
            Ok(())
        },
    );
    b.post(7);
    assert_eq!(next(&out).await, "b:7");
    timeout(LIMIT, arbiter.fired()).await.unwrap();
    a.post("late");
    nothing(&out).await;
    assert_eq!(a.len(), 1, "the losing branch took nothing");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn join_is_all_or_nothing() {
    let q = queue(Policy::Unconstrained, 1);
    let (a, b, out) = (Port::<i32>::new(), Port::<char>::new(), Port::new());
    let o = out.clone();
    let _j = join(&q, &a, &b, true, move |x, y| {
        let o = o.clone();
        async move {
            o.post((x, y));
            Ok(())
        }
    })
    .unwrap();
    a.post(1);
    a.post(2);
    nothing(&out).await;
    assert_eq!(a.len(), 2, "no item is consumed until both ports have one");
    b.post('x');
    assert_eq!(next(&out).await, (1, 'x'));
    assert_eq!(a.len(), 1);
    assert!(join(&q, &a, &a.clone(), false, |_, _| async { Ok(()) }).is_none());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn multiple_item_receive_waits_for_all() {
    let q = queue(Policy::Unconstrained, 1);
    let (input, out) = (Port::new(), Port::new());
    let o = out.clone();
    let _r = receive_n(&q, &input, 3, true, move |items: Vec<i32>| {
        let o = o.clone();
        async move {
            o.post(items);
            Ok(())
        }
    });
    input.post(1);
    input.post(2);
    nothing(&out).await;
    assert_eq!(input.len(), 2);
    input.post(3);
    assert_eq!(next(&out).await, vec![1, 2, 3]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn failing_and_panicking_handlers_are_reported_and_the_queue_serves_on() {
    let q = queue(Policy::Unconstrained, 1);
    q.enqueue(async { Err("broken sensor".into()) }).await;
    let f = next(q.errors()).await;
    assert_eq!((f.message.as_str(), f.panicked), ("broken sensor", false));
    q.enqueue(async { panic!("handler bug") }).await;
    let f = next(q.errors()).await;
    assert_eq!((f.message.as_str(), f.panicked), ("handler bug", true));
    let out = Port::new();
    let o = out.clone();
    q.enqueue(async move {
        o.post("still serving");
        Ok(())
    })
    .await;
    assert_eq!(next(&out).await, "still serving");
    assert_eq!(q.failed(), 2);
}

/// A task that waits for `gate` before finishing, to keep a worker busy.
async fn hold(q: &DispatcherQueue, gate: &Port<()>) {
    let g = gate.clone();
    q.enqueue(async move {
        g.take().await;
        Ok(())
    })
    .await;
}

/// Waits until the worker has started the holding task, so no task waits in the queue.
async fn hold_started(q: &DispatcherQueue) {
    timeout(LIMIT, async {
        while q.waiting() > 0 {
            tokio::task::yield_now().await
        }
    })
    .await
    .expect("the worker starts the holding task");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn discard_policy_drops_the_oldest_waiting_task() {
    let q = queue(Policy::Discard { depth: n(2) }, 1);
    let (gate, out) = (Port::new(), Port::new());
    hold(&q, &gate).await;
    hold_started(&q).await;
    let mut outcomes = Vec::new();
    for i in 0..4 {
        let o = out.clone();
        outcomes.push(
            q.enqueue(async move {
                o.post(i);
                Ok(())
            })
            .await,
        );
    }
    assert_eq!(
        outcomes,
        [
            Enqueued::Accepted,
            Enqueued::Accepted,
            Enqueued::DiscardedOldest,
            Enqueued::DiscardedOldest
        ]
    );
    assert_eq!(q.discarded(), 2);
    gate.post(());
    assert_eq!(next(&out).await, 2);
    assert_eq!(next(&out).await, 3);
    nothing(&out).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn throttle_policy_makes_the_poster_wait() {
    let q = queue(Policy::Throttle { depth: n(1) }, 1);
    let gate = Port::new();
    hold(&q, &gate).await;
    hold_started(&q).await;
    q.enqueue(async { Ok(()) }).await; // fills the one waiting place
    let q2 = q.clone();
    let mut blocked = tokio::spawn(async move { q2.enqueue(async { Ok(()) }).await });
    assert!(
        timeout(Duration::from_millis(50), &mut blocked)
            .await
            .is_err(),
        "the poster waits while the queue is full"
    );
    gate.post(());
    assert_eq!(
        timeout(LIMIT, blocked).await.unwrap().unwrap(),
        Enqueued::Accepted
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn interleave_runs_exclusive_alone_concurrent_together_and_teardown_once() {
    let q = queue(Policy::Unconstrained, 4);
    let (get, update, drop_port, out) = (
        Port::<u32>::new(),
        Port::<u32>::new(),
        Port::<()>::new(),
        Port::new(),
    );
    let active = Arc::new(AtomicUsize::new(0));
    let exclusive_active = Arc::new(AtomicUsize::new(0));
    let barrier = Arc::new(Barrier::new(2));
    let (a1, x1, b1, o1) = (
        active.clone(),
        exclusive_active.clone(),
        barrier.clone(),
        out.clone(),
    );
    let (a2, x2, o2) = (active.clone(), exclusive_active.clone(), out.clone());
    let o3 = out.clone();
    let mut interleave = Interleave::builder(&q)
        .concurrent(&get, move |i| {
            let (a, x, b, o) = (a1.clone(), x1.clone(), b1.clone(), o1.clone());
            async move {
                a.fetch_add(1, Ordering::SeqCst);
                assert_eq!(
                    x.load(Ordering::SeqCst),
                    0,
                    "no exclusive handler runs beside a concurrent one"
                );
                // Two concurrent handlers must be inside at once to pass the barrier.
                if i < 2 {
                    timeout(LIMIT, b.wait())
                        .await
                        .expect("concurrent handlers run together");
                }
                a.fetch_sub(1, Ordering::SeqCst);
                o.post(format!("get{i}"));
                Ok(())
            }
        })
        .exclusive(&update, move |i| {
            let (a, x, o) = (a2.clone(), x2.clone(), o2.clone());
            async move {
                x.fetch_add(1, Ordering::SeqCst);
                assert_eq!(
                    a.load(Ordering::SeqCst),
                    0,
                    "an exclusive handler runs alone"
                );
                tokio::time::sleep(Duration::from_millis(5)).await;
                assert_eq!(x.load(Ordering::SeqCst), 1);
                x.fetch_sub(1, Ordering::SeqCst);
                o.post(format!("update{i}"));
                Ok(())
            }
        })
        .teardown(&drop_port, move |()| {
            let o = o3.clone();
            async move {
                o.post("drop".to_string());
                Ok(())
            }
        })
        .activate();
    get.post(0);
    get.post(1);
    let mut seen = vec![next(&out).await, next(&out).await];
    seen.sort();
    assert_eq!(seen, ["get0", "get1"]);
    for i in 0..3 {
        update.post(i);
    }
    for i in 0..3 {
        assert_eq!(
            next(&out).await,
            format!("update{i}"),
            "exclusive handlers start in message order"
        );
    }
    drop_port.post(());
    assert_eq!(next(&out).await, "drop");
    timeout(LIMIT, interleave.ended()).await.unwrap();
    assert!(interleave.is_ended());
    get.post(5);
    drop_port.post(());
    nothing(&out).await;
    assert_eq!(get.len(), 1, "after teardown messages stay in their ports");
    timeout(LIMIT, interleave.stopped())
        .await
        .expect("every receiver returns after the teardown");
    assert_eq!(get.len(), 1, "and no receiver holds one back");
    assert_eq!(q.failed(), 0, "no handler assertion failed");
}
