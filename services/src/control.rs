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

use serde::{Deserialize, Serialize};

use crate::harmonic::HarmonicField;
use crate::kinematics::{Chain, JointRange};
use crate::math::{DMatrix, DVector};
use crate::potential::{self, Evaluation, PotentialKind};
use crate::predicate::{PhiDot, Predicate, PredicateConfig, State};
use crate::resource::{
    ControllerSpec, EffectorMap, ResourceName, ResourceSet, TypeError, TypedController,
};
use crate::signal::Signal;

/// Why settings were refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SettingsError {
    #[error("{name} must be a finite number above zero, got {value}")]
    NotPositive { name: &'static str, value: f64 },
    #[error("the damping maximum ({max}) must be at least the damping threshold ({threshold})")]
    DampingBelowThreshold { threshold: f64, max: f64 },
}

fn positive(name: &'static str, value: f64) -> Result<f64, SettingsError> {
    if value > 0.0 && value.is_finite() {
        Ok(value)
    } else {
        Err(SettingsError::NotPositive { name, value })
    }
}

/// The damping rule of the least-squares pseudoinverse.
///
/// With `s` the smallest singular value of `J` (the square root of the smallest eigenvalue of
/// `J J^T`, or of `J^T J` when `J` has more rows than columns):
///
/// `lambda^2 = 0` when `s >= threshold`, else `lambda^2 = (1 - (s / threshold)^2) * max^2`
///
/// (Nakamura & Hanafusa's rule, on the singular value as Maciejewski & Klein do), and
/// `J# = J^T (J J^T + lambda^2 I)^-1`. Far from singularities this is the exact pseudoinverse; at
/// them the damping reaches `max`.
///
/// **Invariant**: `0 < threshold <= max`, both finite. With it, every singular value's gain
/// `s / (s^2 + lambda^2)` is at most `1 / threshold`, so `|J# g| <= |g| / threshold` everywhere,
/// singular or not.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "DampingFields")]
pub struct Damping {
    threshold: f64,
    max: f64,
}

#[derive(Deserialize)]
struct DampingFields {
    threshold: f64,
    max: f64,
}

impl TryFrom<DampingFields> for Damping {
    type Error = SettingsError;
    fn try_from(f: DampingFields) -> Result<Self, SettingsError> {
        Damping::new(f.threshold, f.max)
    }
}

impl Damping {
    pub fn new(threshold: f64, max: f64) -> Result<Self, SettingsError> {
        let threshold = positive("the damping threshold", threshold)?;
        let max = positive("the damping maximum", max)?;
        if max < threshold {
            return Err(SettingsError::DampingBelowThreshold { threshold, max });
        }
        Ok(Self { threshold, max })
    }

    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    pub fn max(&self) -> f64 {
        self.max
    }

    /// `lambda^2` for smallest singular value `s`.
    pub fn lambda_squared(&self, s: f64) -> f64 {
        if s >= self.threshold {
            0.0
        } else {
            let r = s / self.threshold;
            (1.0 - r * r) * self.max * self.max
        }
    }
}

impl Default for Damping {
    /// 0.05 and 0.1: a 7-DOF arm's translational Jacobian has singular values of order 0.1–1 m/rad
    /// in its workspace, so damping starts only close to a singularity.
    fn default() -> Self {
        Self {
            threshold: 0.05,
            max: 0.1,
        }
    }
}

/// `J# g` by damped least squares (see [`Damping`]). Never NaN for finite input.
pub fn damped_solve(j: &DMatrix<f64>, g: &DVector<f64>, damping: &Damping) -> DVector<f64> {
    let (m, n) = j.shape();
    if m == 0 || n == 0 {
        return DVector::zeros(n);
    }
    let wide = m <= n;
    let gram = if wide {
        j * j.transpose()
    } else {
        j.transpose() * j
    };
    let eig = gram.symmetric_eigen();
    let smallest = eig
        .eigenvalues
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .max(0.0);
    let l2 = damping.lambda_squared(smallest.sqrt());
    let rhs = if wide { g.clone() } else { j.transpose() * g };
    let mut y = eig.eigenvectors.transpose() * rhs;
    for (yi, &ev) in y.iter_mut().zip(eig.eigenvalues.iter()) {
        // ev.max(0) + l2 > 0: l2 is zero only when every eigenvalue is at least threshold^2.
        *yi /= ev.max(0.0) + l2;
    }
    let x = eig.eigenvectors * y;
    if wide { j.transpose() * x } else { x }
}

/// Which rows the superiors of a controller constrain (see the module documentation).
///
/// The paper's projection leaves an inferior free in every direction that does not change a
/// superior's potential to first order, which includes moving *across* a superior's error. With
/// steps of finite size that costs the superior at second order: a persistent inferior holds it at
/// an offset of the order of the inferior's step (centimetres for a reach under joint centring at
/// the default step bound). The strict projection has no such offset, and is the default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Projection {
    /// Equation 1 of the paper: the nullspace of each superior's potential gradient `d(phi)/d(tau)`.
    Gradient,
    /// The nullspace of every superior's task Jacobian `d(sigma)/d(tau)`.
    #[default]
    Task,
}

/// An orthonormal basis of constrained directions in motor space.
#[derive(Clone, Debug)]
pub struct RowBasis {
    dim: usize,
    rows: Vec<DVector<f64>>,
}

impl RowBasis {
    /// Rows whose part outside the basis is below this norm, or below `1e-9` of their own norm,
    /// add nothing (a superior at its goal has a zero gradient and constrains nothing).
    pub const TOLERANCE: f64 = 1e-12;

    pub fn new(dim: usize) -> Self {
        Self {
            dim,
            rows: Vec::new(),
        }
    }

    pub fn rank(&self) -> usize {
        self.rows.len()
    }

    /// `v <- (I - B^T B) v`, with one re-orthogonalization pass ("twice is enough").
    pub fn project_out(&self, v: &mut DVector<f64>) {
        for _ in 0..2 {
            for b in &self.rows {
                let c = b.dot(v);
                v.axpy(-c, b, 1.0);
            }
        }
    }

    /// Adds `row` to the constrained directions.
    pub fn add(&mut self, row: DVector<f64>) {
        debug_assert_eq!(row.len(), self.dim);
        if self.rows.len() == self.dim {
            return;
        }
        let norm = row.norm();
        let mut r = row;
        self.project_out(&mut r);
        let rest = r.norm();
        if rest > Self::TOLERANCE && rest > 1e-9 * norm {
            r /= rest;
            self.rows.push(r);
        }
    }
}

/// How a task's Jacobian sits in the motor space.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskJacobian {
    /// `d(sigma)/d(tau)` is the identity on the columns `offset .. offset + gradient.len()`.
    Identity { offset: usize },
    /// `d(sigma)/d(tau)` is `block` on the columns `offset .. offset + block.ncols()` and zero
    /// elsewhere. The pseudoinverse is taken of the block alone, so its damping does not depend
    /// on which other effectors share the law.
    Block { offset: usize, block: DMatrix<f64> },
}

/// One controller's contribution to a composite step, in motor space of dimension `n`.
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    /// `d(phi)/d(sigma)`, in the error space of the feedback (for the harmonic potential, the
    /// field's descent vector along it).
    pub gradient: DVector<f64>,
    pub jacobian: TaskJacobian,
    pub gain: f64,
}

impl Task {
    /// `-gain * J# grad`, full width.
    pub fn step(&self, n: usize, damping: &Damping) -> DVector<f64> {
        let mut out = DVector::zeros(n);
        match &self.jacobian {
            TaskJacobian::Identity { offset } => {
                let l2 = damping.lambda_squared(1.0);
                out.rows_mut(*offset, self.gradient.len()).axpy(
                    -self.gain / (1.0 + l2),
                    &self.gradient,
                    0.0,
                );
            }
            TaskJacobian::Block { offset, block } => {
                let x = damped_solve(block, &self.gradient, damping);
                out.rows_mut(*offset, block.ncols())
                    .axpy(-self.gain, &x, 0.0);
            }
        }
        out
    }

    /// `d(phi)/d(tau) = grad^T J`, as a column.
    pub fn gradient_row(&self, n: usize) -> DVector<f64> {
        let mut out = DVector::zeros(n);
        match &self.jacobian {
            TaskJacobian::Identity { offset } => {
                out.rows_mut(*offset, self.gradient.len())
                    .copy_from(&self.gradient);
            }
            TaskJacobian::Block { offset, block } => {
                out.rows_mut(*offset, block.ncols())
                    .copy_from(&block.tr_mul(&self.gradient));
            }
        }
        out
    }

    /// The task's first-order motion `J dtau` (what the non-interference property is about).
    pub fn motion(&self, dtau: &DVector<f64>) -> DVector<f64> {
        match &self.jacobian {
            TaskJacobian::Identity { offset } => {
                dtau.rows(*offset, self.gradient.len()).into_owned()
            }
            TaskJacobian::Block { offset, block } => block * dtau.rows(*offset, block.ncols()),
        }
    }

    /// Removes the locked motor variables from the task (their columns become zero).
    fn lock(&mut self, locked: &[bool]) {
        match &mut self.jacobian {
            TaskJacobian::Identity { offset } => {
                for (k, g) in self.gradient.iter_mut().enumerate() {
                    if locked[*offset + k] {
                        *g = 0.0;
                    }
                }
            }
            TaskJacobian::Block { offset, block } => {
                for c in 0..block.ncols() {
                    if locked[*offset + c] {
                        block.column_mut(c).fill(0.0);
                    }
                }
            }
        }
    }

    fn constrain(&self, n: usize, projection: Projection, basis: &mut RowBasis) {
        match (projection, &self.jacobian) {
            (Projection::Gradient, _) => basis.add(self.gradient_row(n)),
            (Projection::Task, TaskJacobian::Identity { offset }) => {
                for i in 0..self.gradient.len() {
                    let mut e = DVector::zeros(n);
                    e[offset + i] = 1.0;
                    basis.add(e);
                }
            }
            (Projection::Task, TaskJacobian::Block { offset, block }) => {
                for r in 0..block.nrows() {
                    let mut row = DVector::zeros(n);
                    row.rows_mut(*offset, block.ncols())
                        .tr_copy_from(&block.row(r));
                    basis.add(row);
                }
            }
        }
    }
}

/// Each task's contribution `N_{<k} dtau_k` (index 0 is the most superior), in motor space of
/// dimension `n`.
pub fn contributions(
    tasks: &[Task],
    n: usize,
    projection: Projection,
    damping: &Damping,
) -> Vec<DVector<f64>> {
    let mut basis = RowBasis::new(n);
    let mut out = Vec::with_capacity(tasks.len());
    for (k, task) in tasks.iter().enumerate() {
        let mut step = task.step(n, damping);
        basis.project_out(&mut step);
        out.push(step);
        if k + 1 < tasks.len() {
            task.constrain(n, projection, &mut basis);
        }
    }
    out
}

/// Composes tasks by priority into one motor step, before step bounds and joint limits.
pub fn compose(
    tasks: &[Task],
    n: usize,
    projection: Projection,
    damping: &Damping,
) -> DVector<f64> {
    contributions(tasks, n, projection, damping)
        .into_iter()
        .fold(DVector::zeros(n), |acc, c| acc + c)
}

/// Sums contributions in priority order so that no component exceeds `max_step`, by priority:
/// each contribution is scaled by the largest `alpha` in `[0, 1]` that fits in what its superiors
/// left. A superior is never slowed down to make room for an inferior.
pub fn bounded_sum(contributions: &[DVector<f64>], n: usize, max_step: f64) -> DVector<f64> {
    let mut sum = DVector::zeros(n);
    for c in contributions {
        let mut alpha: f64 = 1.0;
        for (s, d) in sum.iter().zip(c.iter()) {
            if *d > 0.0 {
                alpha = alpha.min((max_step - s) / d);
            } else if *d < 0.0 {
                alpha = alpha.min((-max_step - s) / d);
            }
        }
        sum.axpy(alpha.max(0.0), c, 1.0);
    }
    sum
}

/// Settings shared by the controllers of a law.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StepSettings {
    /// Fraction of the (damped) Newton step taken per cycle, for controllers without their own.
    pub gain: f64,
    /// Largest change of any motor variable in one cycle (radians or metres).
    pub max_step: f64,
    pub damping: Damping,
    pub predicates: PredicateConfig,
}

impl Default for StepSettings {
    fn default() -> Self {
        Self {
            gain: 0.3,
            max_step: 0.05,
            damping: Damping::default(),
            predicates: PredicateConfig::default(),
        }
    }
}

/// One controller of a law, with an optional gain of its own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LawEntry {
    #[serde(flatten)]
    pub controller: ControllerSpec,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
}

impl From<ControllerSpec> for LawEntry {
    fn from(controller: ControllerSpec) -> Self {
        Self {
            controller,
            gain: None,
        }
    }
}

/// A control law: controllers in decreasing priority (`controllers[1]` subject-to
/// `controllers[0]`, and so on). A plain value: edit it and [`BoundLaw::rebind`] between steps.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControlLaw {
    pub controllers: Vec<LawEntry>,
    #[serde(default)]
    pub projection: Projection,
    #[serde(default)]
    pub settings: StepSettings,
}

impl ControlLaw {
    /// A law of these controllers, most superior first, with default settings.
    pub fn prioritized(controllers: impl IntoIterator<Item = ControllerSpec>) -> Self {
        Self {
            controllers: controllers.into_iter().map(LawEntry::from).collect(),
            ..Self::default()
        }
    }
}

/// Why a law could not be bound.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LawError {
    #[error("a control law needs at least one controller")]
    Empty,
    #[error("controller {index} ({spec}): {source}")]
    Type {
        index: usize,
        spec: ControllerSpec,
        source: Box<TypeError>,
    },
    #[error("controller {index} appears twice in the law")]
    Repeated { index: usize },
    #[error(transparent)]
    Settings(#[from] SettingsError),
}

/// What the robot provides each cycle. Implemented by simulators, by the actor layer over live
/// sensors, and by tests.
pub trait Plant {
    /// The current value of a sensor; `None` when its stimulus is absent or its data is lost.
    fn signal(&self, name: &ResourceName) -> Option<&Signal>;
    /// `d(signal)/d(effector)` now, `error_dim x dim`, for a declared mapping; `None` when it
    /// cannot be had this cycle (the controller then reads as absent).
    fn jacobian(&self, signal: &ResourceName, effector: &ResourceName) -> Option<DMatrix<f64>>;
    /// The effector's current position and joint ranges; `None` when it is not reachable.
    fn effector(&self, name: &ResourceName) -> Option<EffectorState<'_>>;
    /// The kinematic chain an effector drives (for conditioning potentials).
    fn chain(&self, _effector: &ResourceName) -> Option<&Chain> {
        None
    }
    /// The harmonic field planned over a position sensor's space (for the harmonic potential);
    /// `None` when there is none this cycle (the controller then reads as absent).
    fn field(&self, _feedback: &ResourceName) -> Option<&HarmonicField> {
        None
    }
}

/// An effector's state as a plant reports it.
#[derive(Clone, Copy, Debug)]
pub struct EffectorState<'a> {
    pub position: &'a [f64],
    pub ranges: &'a [JointRange],
}

/// Why a step could not be computed: the plant broke its contract. Missing data is not an
/// error (the controllers concerned read as absent); inconsistent data is.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StepError {
    #[error("`{name}`: {reason}")]
    Plant { name: ResourceName, reason: String },
    #[error("the step period must be a finite number above zero, got {0}")]
    Period(f64),
    #[error("the step is not finite (a signal or Jacobian too large to compute with)")]
    NotFinite,
}

/// One controller's outcome in a step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerReport {
    pub controller: ControllerSpec,
    /// `None` when the stimulus was absent.
    pub phi: Option<f64>,
    pub phidot: f64,
    pub predicate: Predicate,
}

/// A position reference for one effector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EffectorCommand {
    pub effector: ResourceName,
    pub position: Vec<f64>,
}

/// The outcome of one control cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Commands for every effector that was reachable (those with no active controller hold).
    pub commands: Vec<EffectorCommand>,
    pub controllers: Vec<ControllerReport>,
    pub state: State,
}

#[derive(Clone, Debug)]
struct Motor {
    name: ResourceName,
    offset: usize,
    dim: usize,
}

/// One controller of a bound law, with all it needs to evaluate itself on a plant: its typed
/// spec, where its effector sits in the law's motor space, and its gain. A controller actor owns
/// one; the law composes what they give.
#[derive(Clone, Debug)]
pub struct BoundController {
    typed: TypedController,
    offset: usize,
    dim: usize,
    gain: f64,
}

/// What one controller gives a cycle: its potential's value and gradient, and its task.
#[derive(Clone, Debug, PartialEq)]
pub struct Contribution {
    pub eval: Evaluation,
    pub task: Task,
}

impl BoundController {
    pub fn spec(&self) -> &ControllerSpec {
        &self.typed.spec
    }

    /// Evaluates the controller on the plant: `None` when its stimulus, effector or Jacobian is
    /// not available this cycle.
    pub fn evaluate(&self, plant: &dyn Plant) -> Result<Option<Contribution>, StepError> {
        let c = &self.typed;
        let spec = &c.spec;
        let bad = |name: &ResourceName, reason: String| StepError::Plant {
            name: name.clone(),
            reason,
        };
        let Some(feedback) = plant.signal(&spec.feedback) else {
            return Ok(None);
        };
        if feedback.ty() != &c.feedback_ty {
            return Err(bad(
                &spec.feedback,
                format!(
                    "the plant gave a {} signal for a {} sensor",
                    feedback.ty(),
                    c.feedback_ty
                ),
            ));
        }
        let reference = match &spec.reference {
            None => None,
            Some(r) => match plant.signal(r) {
                None => return Ok(None),
                Some(s) if s.ty() != &c.feedback_ty => {
                    return Err(bad(
                        r,
                        format!(
                            "the plant gave a {} signal for a {} reference",
                            s.ty(),
                            c.feedback_ty
                        ),
                    ));
                }
                Some(s) => Some(s),
            },
        };
        let Some(effector) = plant.effector(&spec.effector) else {
            return Ok(None);
        };
        check_effector(&spec.effector, &effector, self.dim)?;
        // The harmonic controller descends its field's direction by a bounded step, not along
        // the log-form gradient itself (see `HarmonicField::descent`).
        let mut descent = None;
        let eval = match (spec.potential, reference) {
            (PotentialKind::Hooke, Some(r)) => potential::hooke_between(feedback, r)
                .map_err(|e| bad(&spec.feedback, e.to_string()))?,
            (PotentialKind::Harmonic, _) => {
                let Some(field) = plant.field(&spec.feedback) else {
                    return Ok(None);
                };
                // Outside the grid, in an occupied cell or cut off from the goal the field has
                // no value: no stimulus, like a lost sensor.
                let Ok(eval) = potential::harmonic(field, feedback.values()) else {
                    return Ok(None);
                };
                descent = Some(field.descent(&eval));
                eval
            }
            (PotentialKind::JointCentring, _) => {
                if effector.ranges.len() != feedback.values().len() {
                    return Err(bad(
                        &spec.effector,
                        "its ranges do not match the feedback configuration".into(),
                    ));
                }
                potential::joint_centring(feedback.values(), effector.ranges)
                    .map_err(|e| bad(&spec.effector, e.to_string()))?
            }
            (PotentialKind::Manipulability, _) => {
                let chain = plant.chain(&spec.effector).ok_or_else(|| {
                    bad(
                        &spec.effector,
                        "the plant has no kinematic chain for it".into(),
                    )
                })?;
                potential::manipulability(chain, feedback.values())
                    .map_err(|e| bad(&spec.feedback, e.to_string()))?
            }
            (PotentialKind::Hooke, None) => {
                unreachable!("the type check requires Hooke's reference")
            }
        };
        let jacobian = match c.map {
            EffectorMap::Direct => TaskJacobian::Identity {
                offset: self.offset,
            },
            EffectorMap::Jacobian => {
                let Some(j) = plant.jacobian(&spec.feedback, &spec.effector) else {
                    return Ok(None);
                };
                let m = c.feedback_ty.error_dim();
                if j.shape() != (m, self.dim) {
                    return Err(bad(
                        &spec.feedback,
                        format!(
                            "its Jacobian is {}x{}, expected {m}x{}",
                            j.nrows(),
                            j.ncols(),
                            self.dim
                        ),
                    ));
                }
                if j.iter().any(|v| !v.is_finite()) {
                    return Err(bad(&spec.feedback, "its Jacobian is not finite".into()));
                }
                TaskJacobian::Block {
                    offset: self.offset,
                    block: j,
                }
            }
        };
        let gradient = descent.unwrap_or_else(|| eval.gradient.clone());
        let task = Task {
            gradient,
            jacobian,
            gain: self.gain,
        };
        Ok(Some(Contribution { eval, task }))
    }
}

/// A control law bound to a resource set: type-checked, with its motor space laid out and the
/// `phidot` history of each controller.
#[derive(Clone, Debug)]
pub struct BoundLaw {
    law: ControlLaw,
    controllers: Vec<BoundController>,
    motors: Vec<Motor>,
    dim: usize,
    phidot: Vec<PhiDot>,
}

impl BoundLaw {
    pub fn bind(law: ControlLaw, resources: &ResourceSet) -> Result<Self, LawError> {
        if law.controllers.is_empty() {
            return Err(LawError::Empty);
        }
        let s = &law.settings;
        positive("the gain", s.gain)?;
        positive("the step bound", s.max_step)?;
        positive("the quiescence threshold", s.predicates.epsilon)?;
        let mut controllers = Vec::with_capacity(law.controllers.len());
        let mut motors: Vec<Motor> = Vec::new();
        let mut dim = 0;
        for (index, entry) in law.controllers.iter().enumerate() {
            if let Some(g) = entry.gain {
                positive("a controller's gain", g)?;
            }
            if law.controllers[..index]
                .iter()
                .any(|e| e.controller == entry.controller)
            {
                return Err(LawError::Repeated { index });
            }
            let typed = resources
                .check(&entry.controller)
                .map_err(|source| LawError::Type {
                    index,
                    spec: entry.controller.clone(),
                    source: Box::new(source),
                })?;
            if !motors.iter().any(|m| m.name == typed.spec.effector) {
                let d = typed.effector_ty.dim();
                motors.push(Motor {
                    name: typed.spec.effector.clone(),
                    offset: dim,
                    dim: d,
                });
                dim += d;
            }
            let motor = motors
                .iter()
                .find(|m| m.name == typed.spec.effector)
                .expect("just added");
            let (offset, d) = (motor.offset, motor.dim);
            controllers.push(BoundController {
                typed,
                offset,
                dim: d,
                gain: entry.gain.unwrap_or(s.gain),
            });
        }
        let phidot = vec![PhiDot::new(); controllers.len()];
        Ok(Self {
            law,
            controllers,
            motors,
            dim,
            phidot,
        })
    }

    /// Replaces the law between steps; controllers that stay keep their `phidot` history.
    pub fn rebind(&mut self, law: ControlLaw, resources: &ResourceSet) -> Result<(), LawError> {
        let mut next = Self::bind(law, resources)?;
        for (i, c) in next.controllers.iter().enumerate() {
            if let Some(j) = self
                .controllers
                .iter()
                .position(|o| o.typed.spec == c.typed.spec)
            {
                next.phidot[i] = self.phidot[j].clone();
            }
        }
        *self = next;
        Ok(())
    }

    pub fn law(&self) -> &ControlLaw {
        &self.law
    }

    /// The dimension of the motor space (all effectors of the law).
    pub fn motor_dim(&self) -> usize {
        self.dim
    }

    /// The law's controllers, by priority, each able to evaluate itself.
    pub fn controllers(&self) -> &[BoundController] {
        &self.controllers
    }

    /// Composes the tasks, bounds the step by priority, and handles joint limits by locking: a
    /// joint the step would drive past a limit stops and drops out of every task, and the rest is
    /// composed again, so the other joints take over its share instead of the law stalling against
    /// the limit. At most one pass per motor variable.
    fn limited_step(&self, tasks: &[Task], states: &[Option<EffectorState<'_>>]) -> DVector<f64> {
        let settings = &self.law.settings;
        let mut locked = vec![false; self.dim];
        let mut tasks = tasks.to_vec();
        loop {
            let parts = contributions(&tasks, self.dim, self.law.projection, &settings.damping);
            let dtau = bounded_sum(&parts, self.dim, settings.max_step);
            let mut newly = false;
            for (motor, state) in self.motors.iter().zip(states) {
                let Some(state) = state else { continue };
                for (k, (q, r)) in state.position.iter().zip(state.ranges).enumerate() {
                    let i = motor.offset + k;
                    let target = q + dtau[i];
                    if !locked[i] && dtau[i] != 0.0 && r.clamp(target) != target {
                        locked[i] = true;
                        newly = true;
                    }
                }
            }
            if !newly {
                return dtau;
            }
            for task in &mut tasks {
                task.lock(&locked);
            }
        }
    }

    /// Runs one control cycle `dt` seconds after the previous one: every controller evaluated
    /// in turn, then [`compose`](Self::compose)d.
    pub fn step(&mut self, plant: &dyn Plant, dt: f64) -> Result<Step, StepError> {
        let contributions = self
            .controllers
            .iter()
            .map(|c| c.evaluate(plant))
            .collect::<Result<Vec<_>, _>>()?;
        self.compose(contributions, plant, dt)
    }

    /// Composes the controllers' contributions (one per controller, by priority: `None` without
    /// stimulus) into the cycle's step: nullspace projection, step bounds by priority, joint
    /// limits, commands from the plant's effector states, and each controller's predicate.
    pub fn compose(
        &mut self,
        contributions: Vec<Option<Contribution>>,
        plant: &dyn Plant,
        dt: f64,
    ) -> Result<Step, StepError> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(StepError::Period(dt));
        }
        assert_eq!(
            contributions.len(),
            self.controllers.len(),
            "one contribution per controller"
        );
        let settings = self.law.settings;
        let mut tasks = Vec::with_capacity(self.controllers.len());
        let mut phis = Vec::with_capacity(self.controllers.len());
        for c in contributions {
            match c {
                Some(Contribution { eval, task }) => {
                    phis.push(Some(eval.phi));
                    tasks.push(task);
                }
                None => phis.push(None),
            }
        }
        let mut states = Vec::with_capacity(self.motors.len());
        for motor in &self.motors {
            let state = plant.effector(&motor.name);
            if let Some(state) = &state {
                check_effector(&motor.name, state, motor.dim)?;
            }
            states.push(state);
        }
        let dtau = self.limited_step(&tasks, &states);
        if dtau.iter().any(|v| !v.is_finite()) {
            return Err(StepError::NotFinite);
        }
        let max_step = settings.max_step;
        let commands = self
            .motors
            .iter()
            .zip(&states)
            .filter_map(|(motor, state)| {
                let state = state.as_ref()?;
                let position = state
                    .position
                    .iter()
                    .zip(state.ranges)
                    .zip(dtau.rows(motor.offset, motor.dim).iter())
                    .map(|((q, r), d)| r.clamp(q + d).clamp(q - max_step, q + max_step))
                    .collect();
                Some(EffectorCommand {
                    effector: motor.name.clone(),
                    position,
                })
            })
            .collect();

        let mut reports = Vec::with_capacity(self.controllers.len());
        for (i, phi) in phis.into_iter().enumerate() {
            let estimator = &mut self.phidot[i];
            let predicate = match phi {
                Some(phi) => {
                    estimator.update(phi, dt, &settings.predicates);
                    estimator.predicate()
                }
                None => {
                    estimator.reset();
                    Predicate::Absent
                }
            };
            reports.push(ControllerReport {
                controller: self.controllers[i].typed.spec.clone(),
                phi,
                phidot: estimator.rate(),
                predicate,
            });
        }
        let state = State(reports.iter().map(|r| r.predicate).collect());
        Ok(Step {
            commands,
            controllers: reports,
            state,
        })
    }
}

fn check_effector(
    name: &ResourceName,
    state: &EffectorState<'_>,
    dim: usize,
) -> Result<(), StepError> {
    let reason = if state.position.len() != dim || state.ranges.len() != dim {
        format!(
            "the plant reported {} positions and {} ranges for an effector of {dim}",
            state.position.len(),
            state.ranges.len()
        )
    } else if state.position.iter().any(|v| !v.is_finite()) {
        "its position is not finite".to_string()
    } else {
        return Ok(());
    };
    Err(StepError::Plant {
        name: name.clone(),
        reason,
    })
}

#[cfg(test)]
mod harmonic_tests;
#[cfg(test)]
mod tests;
