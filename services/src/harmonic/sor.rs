//! The baseline: successive over-relaxation of the plain Dirichlet problem for a fixed number
//! of sweeps, as public harmonic-function planners do (the iCub one gives it 500).

use super::{Cell, CellState, Grid, HarmonicError};

/// Settings of [`sor`].
///
/// **Invariant**: `0 < omega < 2` (where SOR converges) and `sweeps >= 1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SorConfig {
    omega: f64,
    sweeps: usize,
}

impl SorConfig {
    /// Relaxation factor `omega` (1 is Gauss–Seidel) and the number of sweeps.
    pub fn new(omega: f64, sweeps: usize) -> Result<Self, HarmonicError> {
        if !(omega > 0.0 && omega < 2.0) {
            return Err(HarmonicError::InvalidSetting {
                name: "the relaxation factor",
                value: omega,
            });
        }
        if sweeps == 0 {
            return Err(HarmonicError::InvalidSetting {
                name: "the sweep count",
                value: 0.0,
            });
        }
        Ok(Self { omega, sweeps })
    }

    /// The relaxation factor.
    pub fn omega(&self) -> f64 {
        self.omega
    }

    /// The number of sweeps.
    pub fn sweeps(&self) -> usize {
        self.sweeps
    }
}

impl Default for SorConfig {
    /// `omega = 1.9`, 500 sweeps: a well-tuned relaxation factor for maps of a few hundred cells
    /// across, on the iCub planner's budget.
    fn default() -> Self {
        Self {
            omega: 1.9,
            sweeps: 500,
        }
    }
}

/// The plain harmonic function `u` (1 on obstacles and outside, 0 on goals) after SOR sweeps.
#[derive(Clone, Debug)]
pub struct SorSolution {
    grid: Grid,
    u: Vec<f64>,
    residual: f64,
}

impl SorSolution {
    /// Every cell's value, in [`super::Dims::index`] order.
    pub fn values(&self) -> &[f64] {
        &self.u
    }

    /// The value of `cell`, if it lies inside the grid.
    pub fn value(&self, cell: Cell) -> Option<f64> {
        self.grid.dims().index(cell).map(|i| self.u[i])
    }

    /// `max |u_i - mean of u over i's neighbours|` over free cells (as
    /// [`super::Potential::residual`]).
    pub fn residual(&self) -> f64 {
        self.residual
    }

    /// The fraction of free cells connected to a goal with a strictly lower neighbour (or a
    /// neighbouring goal), as [`super::Potential::usable_fraction`].
    pub fn usable_fraction(&self) -> f64 {
        // Cells cut off from every goal hold exactly 1 (all their boundary is 1); mark them as
        // infinite so they are not counted, as the potential does.
        let reach = super::reachable(&self.grid);
        let values: Vec<f64> = self
            .u
            .iter()
            .zip(&reach)
            .map(|(&u, &r)| if r { u } else { f64::INFINITY })
            .collect();
        super::potential::usable_fraction(&self.grid, &values)
    }
}

/// Runs `config.sweeps()` lexicographic SOR sweeps from `u = 1` on free cells.
pub fn sor(grid: &Grid, config: &SorConfig) -> SorSolution {
    let dims = grid.dims();
    let [nx, ny, nz] = dims.shape();
    let rank = dims.rank();
    // A padded copy: one layer of obstacles around the grid (in 2D, only in x and y).
    let (px, py) = (nx + 2, ny + 2);
    let pz = if rank == 3 { nz + 2 } else { 1 };
    let off = usize::from(rank == 3);
    let (sy, sz) = (px, px * py);
    let mut u = vec![1.0; px * py * pz];
    let mut free = Vec::new();
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let i = x + nx * (y + ny * z);
                let p = (x + 1) + sy * (y + 1) + sz * (z + off);
                match grid.cells()[i] {
                    CellState::Free => free.push(p as u32),
                    CellState::Goal => u[p] = 0.0,
                    CellState::Obstacle => {}
                }
            }
        }
    }
    let omega = config.omega;
    if rank == 2 {
        for _ in 0..config.sweeps {
            for &p in &free {
                let p = p as usize;
                let mean = 0.25 * (u[p - 1] + u[p + 1] + u[p - sy] + u[p + sy]);
                u[p] += omega * (mean - u[p]);
            }
        }
    } else {
        for _ in 0..config.sweeps {
            for &p in &free {
                let p = p as usize;
                let mean =
                    (u[p - 1] + u[p + 1] + u[p - sy] + u[p + sy] + u[p - sz] + u[p + sz]) / 6.0;
                u[p] += omega * (mean - u[p]);
            }
        }
    }
    let mut residual: f64 = 0.0;
    for &p in &free {
        let p = p as usize;
        let mut sum = u[p - 1] + u[p + 1] + u[p - sy] + u[p + sy];
        if rank == 3 {
            sum += u[p - sz] + u[p + sz];
        }
        residual = residual.max((sum / (2 * rank) as f64 - u[p]).abs());
    }
    let mut out = vec![1.0; dims.len()];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                out[x + nx * (y + ny * z)] = u[(x + 1) + sy * (y + 1) + sz * (z + off)];
            }
        }
    }
    SorSolution {
        grid: grid.clone(),
        u: out,
        residual,
    }
}
