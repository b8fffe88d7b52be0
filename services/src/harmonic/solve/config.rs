//! The solver's settings, and what a solve did.

use super::HarmonicError;

/// Settings of [`solve`](super::solve).
///
/// **Invariant**: `0 < tolerance <= 1e-10` and `max_cycles >= 1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolverConfig {
    tolerance: f64,
    max_cycles: usize,
    elimination: bool,
}

impl SolverConfig {
    /// `tolerance` bounds the residual `max |w_i - mean of w over i's neighbours|` of each
    /// scaled sub-problem, whose largest boundary value is 1; `max_cycles` bounds the multigrid
    /// cycles of each. A band is cut where its values fall below `100 * tolerance` (at least
    /// `1e-12`), and values below `1e-7` are left to the next band, so the relative accuracy of
    /// `1 - u` is about `1e7 * tolerance` per band.
    pub fn new(tolerance: f64, max_cycles: usize) -> Result<Self, HarmonicError> {
        if !(tolerance > 0.0 && tolerance <= 1e-10) {
            return Err(HarmonicError::InvalidSetting {
                name: "the tolerance",
                value: tolerance,
            });
        }
        if max_cycles == 0 {
            return Err(HarmonicError::InvalidSetting {
                name: "the cycle budget",
                value: 0.0,
            });
        }
        Ok(Self {
            tolerance,
            max_cycles,
            elimination: true,
        })
    }

    /// Whether thin parts of the map (corridors) are solved by elimination in bands reaching
    /// down to `1e-100` (on by default), or every band by multigrid. Open space is solved by
    /// multigrid either way: there elimination gives up.
    pub fn with_elimination(self, elimination: bool) -> Self {
        Self {
            elimination,
            ..self
        }
    }

    /// See [`SolverConfig::with_elimination`].
    pub fn elimination(&self) -> bool {
        self.elimination
    }

    /// The residual tolerance of each scaled sub-problem.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// The multigrid cycle budget of each scaled sub-problem.
    pub fn max_cycles(&self) -> usize {
        self.max_cycles
    }

    /// Where a band may be cut: its values next to the cut must be at most this.
    pub(super) fn cut(&self) -> f64 {
        f64::max(1e-12, 100.0 * self.tolerance)
    }
}

impl Default for SolverConfig {
    /// `1e-14` and 100 cycles: within two orders of magnitude of rounding, and far more cycles
    /// than a sub-problem takes (20 from scratch at most, on the maps of the tests and benches).
    fn default() -> Self {
        Self {
            tolerance: 1e-14,
            max_cycles: 100,
            elimination: true,
        }
    }
}

/// What a solve did.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SolveStats {
    /// Multigrid cycles (outer Krylov iterations), summed over all bands.
    pub cycles: usize,
    /// Bands solved, retries with a deeper band included.
    pub bands: usize,
    /// Unknowns summed over all bands, per free cell connected to a goal: the work of the march
    /// relative to one solve of the whole map.
    pub work: f64,
    /// Cells taken unchanged from the warm start (far enough from every change).
    pub kept: usize,
    /// Bands solved by elimination (no cycles), among [`SolveStats::bands`].
    pub eliminated_bands: usize,
    /// Of those, bands eliminated in two sides at once (on two cores where there are two).
    pub split_bands: usize,
    /// Bands of a warm start's plan taken again with their stored factors (by substitution, or
    /// copied where nothing they depend on changed): not counted in [`SolveStats::bands`].
    pub reused_bands: usize,
    /// Of those, bands whose inputs all changed by the same factor, so that their values did
    /// too: taken with `phi` offset, without solving.
    pub shifted_bands: usize,
    /// The largest final residual of any band, relative to its scale.
    pub max_band_residual: f64,
}
