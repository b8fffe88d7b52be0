//! Control laws live: a law's controllers bound by URI to sensors, references and effectors on
//! any node, cycled by a supervisor.
//!
//! [`LawRunner`] is one law's control cycle: it resolves each resource the law names
//! (`<node>/<name>`) to its service, reads its contract and type, and type-checks the law at
//! bind time ([`LawRunner::bind`]); it finds the robots on those nodes and subscribes to their
//! frames. Each [`cycle`](LawRunner::cycle) reads each robot's latest frame (typed and shared
//! when the robot is in this node) and requests whatever no frame carries (a reference a client
//! set), all at once, each under a timeout; it has each controller's actor (`controller`)
//! evaluate its potential, gradient and Jacobian on that snapshot, takes all their
//! contributions at once from one port (a CCR join), composes them (nullspace composition,
//! step bounds, joint limits — `cb_services::BoundLaw::compose`), and commands the effectors
//! (a put on a robot's command key). A resource that does not answer, or whose robot's frames
//! have stopped, reads as absent: its controllers report `-` and send no command, and the
//! effectors' watchdogs hold them.
//!
//! [`Law::start`] runs a runner in a supervisor actor on the node's arbiter and serves it: the law at
//! `cb/<node>/law/<name>` ([`LawStatus`], published every cycle; `replace` with a new law swaps
//! it between cycles; `drop` stops it) and each controller at
//! `cb/<node>/controller/<name>.<priority>` ([`ControllerStatus`]).
//!
//! **Restart strategy: one-for-one with a limit.** A controller fails when a cycle finds its data
//! inconsistent (a signal of the wrong type or shape, a reply that breaks its contract, a
//! non-finite step, a panic in its actor). Only the failed controllers are restarted: their
//! counts go up, the law is resolved and bound again (so a robot that came back with a changed
//! resource is re-read) with fresh controller actors (they hold no state of their own), and the
//! other controllers keep their `phidot` history. A controller restarted more than
//! [`LawConfig::max_restarts`] times within [`LawConfig::restart_window`] cycles is removed from
//! the law; a law with no controller left fails. Lost data is not a failure (see above).
//!
//! Modules: `runner` ([`LawRunner`]: bind, gather, step, command, restart), `resolve` (the
//! law's resources found by URI, typed, and their robots' frames subscribed), `read` (what a
//! cycle reads of each resource, a reply or a frame's part, and how it goes into the
//! snapshot), `controller` (each
//! controller as an actix actor on the node's arbiter), `snapshot` ([`Snapshot`], a cycle's view
//! of the robot as a plant), `supervisor` ([`Law`], its actor and its services, on the same arbiter),
//! [`faults`] (panics armed in controllers' actors, for tests and fault drills);
//! here, what they share (configuration, errors, the law's phase).

use std::time::Duration;

use cb_runtime::node::NodeError;
use cb_runtime::wire::Uri;
use cb_services::control::LawError;
use cb_services::{Predicate, ResourceName, Role, State};

use crate::contract::{Address, AddressError, LawPhase, ServiceKind};
use crate::syntax;

mod controller;
pub mod faults;
mod read;
mod resolve;
mod runner;
mod snapshot;
mod supervisor;

pub use runner::{Cycle, LawRunner};
pub use snapshot::Snapshot;
pub use supervisor::Law;

/// How a law cycles and supervises its controllers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LawConfig {
    /// Time between cycles (wall clock).
    pub period: Duration,
    /// How long a cycle waits for each resource it requests before reading it as lost.
    pub call_timeout: Duration,
    /// How old (wall time since it arrived) a robot's latest frame may be before its resources
    /// read as lost; `None` for a robot stepped in lockstep with its owner, whose frames are
    /// never late.
    pub stale_after: Option<Duration>,
    /// How long binding waits for each resource to answer (a peer that has just connected may
    /// take a moment before its queries are routed).
    pub bind_timeout: Duration,
    /// Restarts allowed per controller within `restart_window` cycles before it is removed.
    pub max_restarts: u32,
    pub restart_window: u64,
}

impl Default for LawConfig {
    fn default() -> Self {
        Self {
            period: Duration::from_millis(10),
            call_timeout: Duration::from_millis(250),
            stale_after: Some(Duration::from_millis(250)),
            bind_timeout: Duration::from_secs(3),
            max_restarts: 3,
            restart_window: 100,
        }
    }
}

/// Why a law could not be bound.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BindError {
    #[error(transparent)]
    Address(#[from] AddressError),
    #[error("no {kind} `{name}` is served (looked for `{uri}`){}", known_list(.known))]
    Unknown {
        name: ResourceName,
        kind: ServiceKind,
        uri: Uri,
        known: Vec<String>,
    },
    #[error("`{uri}` does not answer as a {kind}: {reason}")]
    Contract {
        uri: Uri,
        kind: ServiceKind,
        reason: String,
    },
    #[error(transparent)]
    Law(#[from] LawError),
    #[error(transparent)]
    Syntax(#[from] syntax::SyntaxError),
    #[error(transparent)]
    Node(#[from] NodeError),
}

fn known_list(known: &[String]) -> String {
    if known.is_empty() {
        "; that node serves none".into()
    } else {
        format!("; that node serves: {}", known.join(", "))
    }
}

/// One resource the law reads or commands.
#[derive(Clone, Debug)]
struct Bound {
    address: Address,
    uri: Uri,
    role: Role,
    source: Source,
}

/// Where a bound resource's data comes from each cycle.
#[derive(Clone, Debug, PartialEq)]
enum Source {
    /// The frames of the law's `robot`-th robot, under the resource's local name; an effector
    /// is commanded by a put on its command key.
    Frame { robot: usize, local: ResourceName },
    /// A request each cycle (and an `update` to command): a service no robot's frame carries.
    Poll,
    /// A reference service no robot's frame carries, read from its state notifications (its
    /// state requested when bound, and again every `stale_after` to find it gone): no request
    /// on the cycle's path.
    Watch,
}

impl Bound {
    fn name(&self) -> &ResourceName {
        self.address.name()
    }
}

/// Why a running law could not be changed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SetLawError {
    /// The new law does not bind; the old one keeps running.
    #[error(transparent)]
    Bind(#[from] BindError),
    #[error("the law has stopped")]
    Stopped,
}

/// Whether a law is quiescent: its superior controller converged and every other one converged
/// or without stimulus.
pub fn phase_of(state: &State) -> LawPhase {
    match state.0.first() {
        Some(Predicate::Absent) => LawPhase::Lost,
        Some(Predicate::Converged)
            if state
                .0
                .iter()
                .all(|p| matches!(p, Predicate::Converged | Predicate::Absent)) =>
        {
            LawPhase::Quiescent
        }
        _ => LawPhase::Running,
    }
}
