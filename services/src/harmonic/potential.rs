//! A solved potential: values, gradients, descent.

use std::sync::{Arc, OnceLock};

use super::solve::{Plan, SolveStats};
use super::{Cell, CellState, Grid, HarmonicError};
use crate::math::{Point3, Vector3};

/// A harmonic potential in log form, one value per cell of its grid.
///
/// The value of a cell is `phi = -ln(1 - u)`, where `u` is the harmonic function with `u = 1`
/// on obstacles and outside the grid and `u = 0` on goals: `phi = 0` on goals, `+inf` on
/// obstacles and on free cells cut off from every goal, and strictly increasing in `u`
/// elsewhere, so it descends exactly where `u` does. Unlike `u`, it keeps its relative precision
/// however far a cell is from the goal.
///
/// **Invariant**: one value per cell of [`grid`](Self::grid), finite exactly on goals and on free
/// cells connected to a goal.
#[derive(Clone, Debug)]
pub struct Potential {
    grid: Grid,
    phi: Vec<f64>,
    stats: SolveStats,
    /// The absolute and relative residuals, computed when first asked for (they cost an
    /// exponential per neighbour of every cell, a good part of a solve).
    residuals: OnceLock<(f64, f64)>,
    /// How the solve went, for a replan from this potential (shared by clones).
    plan: Arc<Plan>,
}

impl Potential {
    pub(crate) fn new(grid: Grid, phi: Vec<f64>, stats: SolveStats, plan: Arc<Plan>) -> Self {
        Self {
            grid,
            phi,
            stats,
            residuals: OnceLock::new(),
            plan,
        }
    }

    /// The grid this potential was solved on.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Every cell's value, in [`super::Dims::index`] order.
    pub fn values(&self) -> &[f64] {
        &self.phi
    }

    /// The value of `cell`, if it lies inside the grid.
    pub fn value(&self, cell: Cell) -> Option<f64> {
        self.grid.dims().index(cell).map(|i| self.phi[i])
    }

    /// What the solve did.
    pub fn stats(&self) -> &SolveStats {
        &self.stats
    }

    /// The residual of the harmonic function `u` itself, `max |u_i - mean of u over i's
    /// neighbours|` over free cells connected to a goal: comparable with any solver of the plain
    /// Dirichlet problem.
    pub fn residual(&self) -> f64 {
        self.residuals().0
    }

    /// The residual relative to each cell's own scale, `max |1 - mean of (1 - u) over i's
    /// neighbours / (1 - u_i)|`: small only if every cell, however far from the goal, satisfies
    /// its equation to that relative precision.
    pub fn relative_residual(&self) -> f64 {
        self.residuals().1
    }

    /// Bytes kept for replanning from this potential (the factors of its eliminated bands).
    pub fn plan_bytes(&self) -> usize {
        self.plan.bytes()
    }

    pub(crate) fn plan(&self) -> &Plan {
        &self.plan
    }

    fn residuals(&self) -> (f64, f64) {
        *self
            .residuals
            .get_or_init(|| residuals(&self.grid, &self.phi))
    }

    fn reachable(&self, i: usize) -> bool {
        self.phi[i].is_finite()
    }

    fn check(&self, cell: Cell) -> Result<usize, HarmonicError> {
        let i = self
            .grid
            .dims()
            .index(cell)
            .ok_or(HarmonicError::OutOfBounds { cell })?;
        match self.grid.cells()[i] {
            CellState::Obstacle => Err(HarmonicError::InObstacle { cell }),
            _ if !self.reachable(i) => Err(HarmonicError::Unreachable { cell }),
            _ => Ok(i),
        }
    }

    /// The upwind gradient of the potential at a cell: along each axis, the difference to the
    /// lower of the two neighbours if it is lower than the cell, else 0 (`z = 0` in 2D).
    ///
    /// It is zero exactly where no neighbour is lower (on goals), and otherwise `-gradient`
    /// points into the cells the potential descends to: a step along it lowers the potential.
    pub fn gradient(&self, cell: Cell) -> Result<Vector3<f64>, HarmonicError> {
        let i = self.check(cell)?;
        Ok(self.gradient_index(i))
    }

    fn gradient_index(&self, i: usize) -> Vector3<f64> {
        let dims = self.grid.dims();
        let mut lower = [[f64::INFINITY; 2]; 3];
        dims.for_each_neighbour(i, |axis, j| {
            let side = usize::from(j > i);
            lower[axis][side] = self.phi[j];
        });
        let here = self.phi[i];
        let mut g = Vector3::zeros();
        for axis in 0..dims.rank() {
            let [minus, plus] = lower[axis];
            let (dm, dp) = (here - minus, here - plus);
            if dm > 0.0 && dm >= dp {
                g[axis] = dm;
            } else if dp > 0.0 {
                g[axis] = -dp;
            }
        }
        g
    }

    /// The gradient at a continuous position, in cell units (cell `(x, y, z)` spans
    /// `[x, x + 1) x [y, y + 1) x [z, z + 1)`; `z` is ignored in 2D): the multilinear
    /// interpolation of [`gradient`](Self::gradient) between the centres of the surrounding cells
    /// that are free and connected to a goal (others do not count, and the weights of those that
    /// do are renormalized).
    pub fn gradient_at(&self, point: &Point3<f64>) -> Result<Vector3<f64>, HarmonicError> {
        let dims = self.grid.dims();
        let rank = dims.rank();
        let shape = dims.shape();
        let mut containing = [0usize; 3];
        for a in 0..rank {
            let p = point[a];
            if !(p >= 0.0 && p < shape[a] as f64) {
                return Err(HarmonicError::PointOutside {
                    point: [point.x, point.y, point.z],
                });
            }
            containing[a] = p as usize;
        }
        let [x, y, z] = containing;
        self.check(Cell::new(x, y, z))?;
        // Corners: the cell centres around the point.
        let (base, t) = corners(point, rank);
        let mut sum = Vector3::zeros();
        let mut weight = 0.0;
        for corner in 0..(1usize << rank) {
            let mut w = 1.0;
            let mut c = [0usize; 3];
            let mut inside = true;
            for a in 0..rank {
                let bit = (corner >> a) & 1;
                let ca = base[a] + bit as isize;
                if ca < 0 || ca as usize >= shape[a] {
                    inside = false;
                    break;
                }
                c[a] = ca as usize;
                w *= if bit == 1 { t[a] } else { 1.0 - t[a] };
            }
            if !inside || w == 0.0 {
                continue;
            }
            let Some(i) = dims.index(Cell::new(c[0], c[1], c[2])) else {
                continue;
            };
            if self.grid.cells()[i] != CellState::Obstacle && self.reachable(i) {
                sum += w * self.gradient_index(i);
                weight += w;
            }
        }
        // The containing cell's centre is a corner of weight at least 2^-rank, so weight > 0.
        Ok(sum / weight)
    }

    /// The path of steepest descent from `start` to a goal: each step goes to the face
    /// neighbour of lowest potential (or to a neighbouring goal, if there is one). The potential
    /// falls strictly along the path, so no cell is visited twice.
    ///
    /// Fails if `start` is outside the grid, in an obstacle, cut off from every goal, or (which
    /// a sound potential rules out) at a cell with no lower neighbour.
    pub fn descend(&self, start: Cell) -> Result<Vec<Cell>, HarmonicError> {
        let dims = self.grid.dims();
        let mut i = self.check(start)?;
        let mut path = vec![start];
        let cells = self.grid.cells();
        while cells[i] != CellState::Goal {
            let mut best: Option<(usize, f64)> = None;
            let mut goal = None;
            dims.for_each_neighbour(i, |_, j| {
                if cells[j] == CellState::Goal {
                    goal = Some(j);
                }
                if best.is_none_or(|(_, b)| self.phi[j] < b) {
                    best = Some((j, self.phi[j]));
                }
            });
            let next = match (goal, best) {
                (Some(g), _) => g,
                (None, Some((j, v))) if v < self.phi[i] => j,
                _ => {
                    return Err(HarmonicError::Stalled {
                        cell: dims.cell(i).unwrap_or(start),
                    });
                }
            };
            i = next;
            path.push(dims.cell(i).unwrap_or(start));
        }
        Ok(path)
    }

    /// The fraction of free cells connected to a goal whose gradient is usable: a neighbour
    /// (or a goal next to it) has a strictly lower potential.
    pub fn usable_fraction(&self) -> f64 {
        usable_fraction(&self.grid, &self.phi)
    }
}

/// The fraction of free cells with a finite value in `values` that have a strictly lower
/// neighbour or a neighbouring goal (1 if there are none).
pub(crate) fn usable_fraction(grid: &Grid, values: &[f64]) -> f64 {
    let dims = grid.dims();
    let cells = grid.cells();
    let mut free = 0usize;
    let mut usable = 0usize;
    for i in 0..dims.len() {
        if cells[i] != CellState::Free || !values[i].is_finite() {
            continue;
        }
        free += 1;
        let mut ok = false;
        dims.for_each_neighbour(i, |_, j| {
            ok |= cells[j] == CellState::Goal || values[j] < values[i];
        });
        usable += usize::from(ok);
    }
    if free == 0 {
        1.0
    } else {
        usable as f64 / free as f64
    }
}

/// The absolute residual of `u = 1 - exp(-phi)` and the relative one of `v = exp(-phi)`.
fn residuals(grid: &Grid, phi: &[f64]) -> (f64, f64) {
    let dims = grid.dims();
    let cells = grid.cells();
    let degree = (2 * dims.rank()) as f64;
    let mut absolute: f64 = 0.0;
    let mut relative: f64 = 0.0;
    for i in 0..dims.len() {
        if cells[i] != CellState::Free || !phi[i].is_finite() {
            continue;
        }
        let mut sum = 0.0;
        dims.for_each_neighbour(i, |_, j| sum += (phi[i] - phi[j]).exp());
        let r = (1.0 - sum / degree).abs();
        relative = relative.max(r);
        absolute = absolute.max(r * (-phi[i]).exp());
    }
    (absolute, relative)
}

/// For a point in grid coordinates, the lowest of the cell centres around it (`base`) and the
/// point's fractional position between them (`t`), along the first `rank` axes.
pub(crate) fn corners(point: &Point3<f64>, rank: usize) -> ([isize; 3], [f64; 3]) {
    let mut base = [0isize; 3];
    let mut t = [0.0; 3];
    for a in 0..rank {
        let q = point[a] - 0.5;
        let f = q.floor();
        base[a] = f as isize;
        t[a] = q - f;
    }
    (base, t)
}
