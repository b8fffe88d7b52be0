//! Controllers `dtau = -k J# grad(phi)` and their prioritized ("subject-to") composition.
//!
//! # The controller
//! A primitive controller `c(phi, sigma, tau)` evaluates its potential on the feedback `sigma`
//! (against a reference, for Hooke's law), giving `grad = d(phi)/d(sigma)` in the error space of
//! `sigma`, and maps it to the effector through the task Jacobian `J = d(sigma)/d(tau)` (the
//! identity when the effector *is* the feedback's configuration):
//!
//! `dtau = -gain * J# grad`, with `J#` the damped least-squares pseudoinverse (see [`Damping`]).
//!
//! For Hooke's law this is the resolved-rate step that removes a fraction `gain` of the error per
//! cycle; for potentials on a configuration it is gradient descent. The harmonic potential's
//! log-form gradient has about the same size anywhere far from its goal, so its controller uses
//! the gradient's direction only: `grad` is replaced by the field's descent vector
//! ([`HarmonicField::descent`]), of length `min(step, phi / |grad|)`. A hand then moves about
//! `gain * step` per cycle far from the goal (one cell by default), and slows to the Newton step
//! toward `phi = 0` near it. Where the plant has no field, or the feedback is outside the field's
//! grid, in an occupied cell or cut off from the goal, the controller reads absent (`-`): it
//! drives nothing, like a controller whose sensor is lost.
//!
//! # Composition
//! A control law lists controllers from the most superior to the most inferior. Each controller's
//! step is projected into the nullspace of *all* superior ones before it is added:
//!
//! `dtau = sum_k N_{<k} dtau_k`, `N_{<k} = I - B_k^T B_k` with `B_k` an orthonormal basis of the
//! rows that the superiors of `k` constrain.
//!
//! Two choices of those rows ([`Projection`]): the paper's equation 1 uses each superior's
//! potential gradient in motor space, `d(phi)/d(tau) = grad^T J` (one row: an inferior cannot change
//! a superior's *potential* to first order); the strict task-space projection uses every row of
//! each superior's task Jacobian `J` (an inferior cannot change a superior's *signal* to first
//! order). Because the basis is built across all superiors, the property holds n levels deep, not
//! just between neighbours. The projector is exact (Gram–Schmidt with re-orthogonalization, not the
//! damped inverse), so superior motion is untouched to rounding.
//!
//! Controllers on disjoint effectors act on disjoint columns of the motor space, so the projection
//! leaves them independent: they run concurrently.
//!
//! After composition the step is bounded by `max_step` per motor variable, by priority (keeping
//! the priorities: each controller's contribution is scaled to fit what its superiors left, so an
//! inferior never slows a superior). A joint the step would drive past a limit is locked — it
//! does not move this cycle — and removed from every task, and the step is composed again without
//! it, so the law does not stall against a limit while other joints could move.
//!
//! # Allocation
//! A cycle on the per-cycle path ([`BoundLaw::step_into`], reusing the previous cycle's
//! [`Step`]) allocates nothing once its buffers are sized, for Hooke's law and joint centring:
//! each controller evaluates into its own [`Contribution`] buffer, the plant lends Jacobians as
//! views, the basis of the superiors' rows lives in one buffer, and the damped solve runs on the
//! stack. The `*_into` functions are that path; the functions without the suffix return new
//! values and are built on them.
//!
//! Modules: `damping` ([`Damping`], [`damped_solve`]), `compose` (the projections, each
//! [`Task`]'s contribution, [`compose`], [`bounded_sum`]), `law` ([`ControlLaw`] and its
//! settings), `bound` ([`Plant`], [`BoundController`], [`BoundLaw`]: a law stepped on a robot).

mod bound;
mod compose;
mod damping;
mod law;

pub use bound::{
    BoundController, BoundLaw, Contribution, ControllerReport, EffectorCommand, EffectorState,
    JacobianView, Plant, Step, StepError,
};
pub use compose::{
    Projection, RowBasis, Task, TaskJacobian, bounded_sum, bounded_sum_into, compose,
    contributions, contributions_into,
};
pub use damping::{Damping, SettingsError, damped_solve, damped_solve_into};
pub use law::{ControlLaw, LawEntry, LawError, StepSettings};

#[cfg(test)]
mod harmonic_tests;
#[cfg(test)]
mod tests;
