//! The middleware layer: CCR-style concurrency on Tokio — and, as it grows, DSS-style services over
//! Zenoh. It knows nothing of the control basis.
//!
//! # Layout
//! - [`wire`]: key expressions and the versioned JSON envelope (the one home of the wire format).
//! - [`node`]: a Zenoh session on a runtime of its own, DSS-style services hosted through CCR
//!   interleaves, calls (with an in-process fast path), subscriptions and the directory.
//! - [`telemetry`]: `RUST_LOG` filtering, JSON logs, Chrome/Perfetto trace files.
//! - [`ccr`]: ports, arbiters (receive, choice, join, multiple-item receive), interleaves, and
//!   dispatcher queues with overload policies.
//!
//! # Entry points
//! Make a [`ccr::DispatcherQueue`] with a [`ccr::Policy`], create [`ccr::Port`]s, and attach
//! handlers with the functions of [`ccr`] ([`ccr::receive`], [`ccr::choice`], [`ccr::join`],
//! [`ccr::receive_n`]) or an [`ccr::Interleave`].

pub mod ccr;
pub mod node;
pub mod telemetry;
pub mod wire;
