//! Prioritized composition: the nullspace of the superiors (by their gradients or their task
//! Jacobians), each task's contribution, and the step bounded by priority.

use serde::{Deserialize, Serialize};

use crate::math::{DMatrix, DVector, fit};

use super::damping::{Damping, damped_solve_into};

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
///
/// Its rows live in one buffer of `dim x dim` values made with the basis, so adding and
/// projecting allocate nothing: a law keeps one and [`clear`](Self::clear)s it every cycle.
#[derive(Clone, Debug)]
pub struct RowBasis {
    dim: usize,
    rank: usize,
    /// Row `r` is `rows[r * dim .. (r + 1) * dim]`; rows at and past `rank` are scratch.
    rows: Vec<f64>,
}

impl RowBasis {
    /// Rows whose part outside the basis is below this norm, or below `1e-9` of their own norm,
    /// add nothing (a superior at its goal has a zero gradient and constrains nothing).
    pub const TOLERANCE: f64 = 1e-12;

    pub fn new(dim: usize) -> Self {
        Self {
            dim,
            rank: 0,
            rows: vec![0.0; dim * dim],
        }
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Empties the basis (keeping its storage).
    pub fn clear(&mut self) {
        self.rank = 0;
    }

    /// `v <- (I - B^T B) v`, re-orthogonalized when one pass cancels most of `v`.
    pub fn project_out(&self, v: &mut DVector<f64>) {
        let v = v.as_mut_slice();
        let before2 = dot(v, v);
        project(&self.rows[..self.rank * self.dim], self.dim, v, before2);
    }

    /// Adds to the constrained directions the row that `fill` writes into a zeroed slot of
    /// length `dim` (no allocation).
    pub fn add_with(&mut self, fill: impl FnOnce(&mut [f64])) {
        if self.rank == self.dim {
            return;
        }
        let (basis, rest) = self.rows.split_at_mut(self.rank * self.dim);
        let slot = &mut rest[..self.dim];
        slot.fill(0.0);
        fill(slot);
        let norm2 = dot(slot, slot);
        let rest2 = project(basis, self.dim, slot, norm2);
        // `rest > TOLERANCE && rest > 1e-9 * norm`, in squares.
        if rest2 > Self::TOLERANCE * Self::TOLERANCE && rest2 > 1e-18 * norm2 {
            let scale = 1.0 / rest2.sqrt();
            slot.iter_mut().for_each(|x| *x *= scale);
            self.rank += 1;
        }
    }
}

/// `a . b` in four independent sums, so that a short product is not one chain of dependent
/// additions (the motor spaces here are 7 to 14 long).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// `v <- (I - B^T B) v` for the rows of `basis` (each `dim` long), with a second pass when the
/// first removed most of `v` ("twice is enough", with the selective test of Daniel, Gragg,
/// Kaufman and Stewart: a pass that keeps more than `1/sqrt(2)` of the norm loses no
/// orthogonality worth a second). Takes and returns the squared norm of `v`, before and after.
fn project(basis: &[f64], dim: usize, v: &mut [f64], before2: f64) -> f64 {
    if basis.is_empty() {
        return before2;
    }
    pass(basis, dim, v);
    let after2 = dot(v, v);
    if after2 >= 0.5 * before2 {
        return after2;
    }
    pass(basis, dim, v);
    dot(v, v)
}

/// One pass of classical Gram–Schmidt in blocks of eight rows: the products of a block are
/// taken against the same `v`, so they do not wait on each other (with the second pass when
/// needed this is "CGS2", as orthogonal as the modified form run twice).
fn pass(basis: &[f64], dim: usize, v: &mut [f64]) {
    const BLOCK: usize = 8;
    for block in basis.chunks(BLOCK * dim) {
        let mut c = [0.0; BLOCK];
        for (ci, b) in c.iter_mut().zip(block.chunks_exact(dim)) {
            *ci = dot(b, v);
        }
        for (ci, b) in c.iter().zip(block.chunks_exact(dim)) {
            for (vi, bi) in v.iter_mut().zip(b) {
                *vi -= ci * bi;
            }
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
    /// A task to fill in (allocates nothing).
    pub fn empty() -> Self {
        Self {
            gradient: DVector::zeros(0),
            jacobian: TaskJacobian::Identity { offset: 0 },
            gain: 0.0,
        }
    }

    /// `-gain * J# grad`, full width.
    pub fn step(&self, n: usize, damping: &Damping) -> DVector<f64> {
        let mut out = DVector::zeros(n);
        self.step_into(damping, out.as_mut_slice());
        out
    }

    /// [`step`](Self::step) into `out` (the motor space's width, overwritten).
    pub fn step_into(&self, damping: &Damping, out: &mut [f64]) {
        out.fill(0.0);
        match &self.jacobian {
            TaskJacobian::Identity { offset } => {
                let scale = -self.gain / (1.0 + damping.lambda_squared(1.0));
                for (o, g) in out[*offset..].iter_mut().zip(self.gradient.iter()) {
                    *o = scale * g;
                }
            }
            TaskJacobian::Block { offset, block } => {
                let part = &mut out[*offset..*offset + block.ncols()];
                damped_solve_into(block, self.gradient.as_slice(), damping, part);
                part.iter_mut().for_each(|x| *x *= -self.gain);
            }
        }
    }

    /// `d(phi)/d(tau) = grad^T J`, as a column.
    pub fn gradient_row(&self, n: usize) -> DVector<f64> {
        let mut out = DVector::zeros(n);
        self.gradient_row_into(out.as_mut_slice());
        out
    }

    /// [`gradient_row`](Self::gradient_row) into a zeroed `out` of the motor space's width.
    fn gradient_row_into(&self, out: &mut [f64]) {
        match &self.jacobian {
            TaskJacobian::Identity { offset } => {
                out[*offset..*offset + self.gradient.len()]
                    .copy_from_slice(self.gradient.as_slice());
            }
            TaskJacobian::Block { offset, block } => {
                for (c, o) in out[*offset..*offset + block.ncols()].iter_mut().enumerate() {
                    *o = block.column(c).dot(&self.gradient);
                }
            }
        }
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

    fn constrain(&self, projection: Projection, basis: &mut RowBasis) {
        match (projection, &self.jacobian) {
            (Projection::Gradient, _) => basis.add_with(|row| self.gradient_row_into(row)),
            (Projection::Task, TaskJacobian::Identity { offset }) => {
                for i in 0..self.gradient.len() {
                    basis.add_with(|row| row[offset + i] = 1.0);
                }
            }
            (Projection::Task, TaskJacobian::Block { offset, block }) => {
                for r in 0..block.nrows() {
                    basis.add_with(|row| {
                        for (o, v) in row[*offset..].iter_mut().zip(block.row(r).iter()) {
                            *o = *v;
                        }
                    });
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
    let mut out = Vec::new();
    let k = contributions_into(tasks, projection, damping, &mut RowBasis::new(n), &mut out);
    out.truncate(k);
    out
}

/// [`contributions`] of the tasks in `tasks`' order into the first entries of `out` (grown,
/// never shrunk, so its vectors are reused from cycle to cycle), with `basis` as scratch (its
/// dimension is the motor space's). Returns how many entries it wrote.
pub fn contributions_into<'a>(
    tasks: impl IntoIterator<Item = &'a Task>,
    projection: Projection,
    damping: &Damping,
    basis: &mut RowBasis,
    out: &mut Vec<DVector<f64>>,
) -> usize {
    let n = basis.dim();
    basis.clear();
    let mut tasks = tasks.into_iter().peekable();
    let mut k = 0;
    while let Some(task) = tasks.next() {
        if out.len() == k {
            out.push(DVector::zeros(n));
        }
        let step = &mut out[k];
        fit(step, n);
        task.step_into(damping, step.as_mut_slice());
        basis.project_out(step);
        if tasks.peek().is_some() {
            task.constrain(projection, basis);
        }
        k += 1;
    }
    k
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
    bounded_sum_into(contributions, max_step, &mut sum);
    sum
}

/// [`bounded_sum`] into `sum` (overwritten; its length is the motor space's).
pub fn bounded_sum_into(contributions: &[DVector<f64>], max_step: f64, sum: &mut DVector<f64>) {
    sum.fill(0.0);
    for c in contributions {
        let mut alpha: f64 = 1.0;
        for (s, d) in sum.iter().zip(c.iter()) {
            // `alpha = min(alpha, room / d)`, dividing only where `alpha` does not fit.
            let room = if *d > 0.0 {
                max_step - s
            } else {
                -max_step - s
            };
            if (*d > 0.0 && alpha * d > room) || (*d < 0.0 && alpha * d < room) {
                alpha = room / d;
            }
        }
        sum.axpy(alpha.max(0.0), c, 1.0);
    }
}
