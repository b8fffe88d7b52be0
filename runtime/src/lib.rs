//! The middleware layer: CCR-style concurrency on Tokio and DSS-style services over Zenoh —
//! services with URIs and contracts, a directory, calls with an in-process fast path, state
//! subscriptions, tracing across processes. It knows nothing of the control basis, and it is the
//! only crate of the project that names `zenoh::` types.
//!
//! # Layout
//! - [`wire`]: key expressions and the versioned JSON envelope (the one home of the wire format).
//! - [`node`]: a Zenoh session on a runtime of its own, DSS-style services hosted through CCR
//!   interleaves, calls (with an in-process fast path), subscriptions and the directory; a
//!   [`node::Service`] refuses a state with a [`node::ServiceError`] that carries the wire's
//!   error code.
//! - [`telemetry`]: `RUST_LOG` filtering, JSON logs, Chrome/Perfetto trace files.
//! - [`ccr`]: ports, arbiters (receive, choice, join, multiple-item receive), interleaves, and
//!   dispatcher queues with overload policies.
//!
//! # Entry points
//! Start a [`node::Node`] from a [`node::NodeConfig`], serve a [`node::Service`] on it
//! ([`node::Node::serve`]), and reach any service by its [`wire::Uri`] ([`node::Node::call`],
//! [`node::Node::subscribe`], [`node::Node::lookup`]). For coordination inside a process, make a [`ccr::DispatcherQueue`] with a [`ccr::Policy`], create [`ccr::Port`]s, and attach
//! handlers with the functions of [`ccr`] ([`ccr::receive`], [`ccr::choice`], [`ccr::join`],
//! [`ccr::receive_n`]) or an [`ccr::Interleave`].

pub mod ccr;
pub mod node;
pub mod telemetry;
pub mod wire;
