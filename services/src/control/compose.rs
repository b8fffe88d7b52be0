//! Prioritized composition: the nullspace of the superiors (by their gradients or their task
//! Jacobians), each task's contribution, and the step bounded by priority.

use serde::{Deserialize, Serialize};

use crate::math::{DMatrix, DVector};

use super::damping::{Damping, damped_solve};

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
    pub(super) fn lock(&mut self, locked: &[bool]) {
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
