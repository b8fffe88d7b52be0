//! Each controller of a running law as an actix actor on its node's arbiter: given a cycle's
//! snapshot, it computes its own potential, gradient and Jacobian and posts what it contributes
//! to the law's join port; the law (its supervisor) takes all of them at once, composes them by
//! priority, and restarts the controllers that fail.

use std::panic::AssertUnwindSafe;
use std::sync::Arc;

use actix::{Actor, Addr, Context, Handler};
use cb_runtime::ccr::Port;
use cb_runtime::node::Node;
use cb_runtime::wire::TraceContext;
use cb_services::control::{BoundController, Contribution, StepError};

use super::Snapshot;

/// Why a controller gave no contribution.
#[derive(Debug)]
pub(super) enum Failure {
    /// Its data broke the contract (the resource it names is `StepError::Plant`'s).
    Step(StepError),
    /// It panicked; the actor stays, the supervisor restarts the controller.
    Panicked(String),
}

/// One controller's answer for one cycle: its priority and what it gives.
pub(super) type Outcome = (usize, Result<Option<Contribution>, Failure>);

/// A controller, by priority, evaluating itself on each snapshot it is sent.
pub(super) struct ControllerActor {
    priority: usize,
    controller: BoundController,
}

impl Actor for ControllerActor {
    type Context = Context<Self>;
}

/// Evaluate on `snapshot` and post the outcome to `reply`.
#[derive(actix::Message)]
#[rtype(result = "()")]
pub(super) struct Evaluate {
    pub snapshot: Arc<Snapshot>,
    pub reply: Port<Outcome>,
    /// The cycle's trace.
    pub trace: TraceContext,
}

impl Handler<Evaluate> for ControllerActor {
    type Result = ();

    fn handle(&mut self, msg: Evaluate, _: &mut Context<Self>) {
        let _span = tracing::info_span!(
            "cb.evaluate",
            priority = self.priority,
            trace_id = %msg.trace.trace_hex()
        )
        .entered();
        // A panic must not take the arbiter (and every actor of the node) down with it.
        let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| {
            super::faults::check(self.controller.spec());
            self.controller.evaluate(&*msg.snapshot)
        }));
        let outcome = match outcome {
            Ok(result) => result.map_err(Failure::Step),
            Err(panic) => Err(Failure::Panicked(
                panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "a panic".into()),
            )),
        };
        msg.reply.post((self.priority, outcome));
    }
}

/// Starts one actor per controller of a bound law on `node`'s arbiter, by priority.
pub(super) fn start(node: &Node, controllers: &[BoundController]) -> Vec<Addr<ControllerActor>> {
    controllers
        .iter()
        .cloned()
        .enumerate()
        .map(|(priority, controller)| {
            ControllerActor::start_in_arbiter(node.arbiter(), move |_| ControllerActor {
                priority,
                controller,
            })
        })
        .collect()
}
