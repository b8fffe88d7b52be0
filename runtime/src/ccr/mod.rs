//! CCR-style coordination primitives (after Microsoft's Concurrency and Coordination Runtime).
//!
//! - A [`Port`] is a queue of messages that any number of posters feed.
//! - Arbiters take messages from ports and hand them to handlers that run as tasks on a
//!   [`DispatcherQueue`]: [`receive`] (one-shot or persistent, optionally with a predicate),
//!   [`choice`] (the first branch to fire wins; the others take nothing), [`join`]
//!   (all-or-nothing over two ports), [`receive_n`] (N messages at once from one port).
//! - An [`Interleave`] runs exclusive handlers alone, concurrent handlers together, and a
//!   teardown handler once at the end.
//! - A [`DispatcherQueue`] runs tasks on a fixed number of workers, with a [`Policy`] for
//!   overload, and reports every failing or panicking task to its error port and to `tracing`.
//!
//! # Guarantees
//! - Messages on one port are taken in the order they were posted (FIFO); a predicate receive
//!   takes the oldest matching message and leaves the others in order.
//! - Taking is atomic: a message is either taken by exactly one arbiter or stays in its port;
//!   cancelling a pending take (a lost `choice` branch, a stopped arbiter) consumes nothing.
//! - A `join` or `receive_n` consumes nothing until all its messages are there.
//! - Interleave: an exclusive handler waits for running concurrent handlers to finish and then
//!   runs alone; once an exclusive handler is waiting, new concurrent handlers wait behind it
//!   (writer-fair, so exclusive handlers are never starved); handlers of one port start in
//!   message order.

mod arbiter;
mod dispatcher;
mod interleave;
mod port;

pub use arbiter::{Arbiter, choice, join, receive, receive_n, receive_where};
pub use dispatcher::{DispatcherQueue, Enqueued, Failure, HandlerResult, Policy};
pub use interleave::{Interleave, InterleaveBuilder};
pub use port::Port;

#[cfg(test)]
mod tests;
