//! Harmonic potentials for collision-free motion (Connolly & Grupen) on 2D and 3D grids.
//!
//! # The problem
//! On a uniform grid of free cells, obstacles and goals ([`Grid`]), `u` is the discrete
//! harmonic function (each free cell the mean of its 4 or 6 face neighbours) with `u = 1` on
//! obstacles and outside the grid and `u = 0` on goals. It has no local minima, so descending
//! it from any free cell connected to a goal reaches a goal.
//!
//! # Why plain `u` is not enough
//! Far from the goal `1 - u` is tiny: along a corridor `w` cells wide it falls by about
//! `exp(-pi / (w + 1))` per cell. Once it is below `1e-16`, `u` rounds to exactly 1 in `f64`
//! and the gradient vanishes — in 99.9% of the free cells of the benchmark's 512 x 512 maze —
//! and `1 - u` itself leaves `f64`'s range (`1e-308`) after a few hundred cells of corridor: the
//! mazes of the tests reach `1 - u = exp(-2600)`, the benchmark's `exp(-10^4)`. No solver of the
//! plain problem, however exact, can give a usable gradient there.
//!
//! # What is computed
//! The potential in log form, `phi = -ln(1 - u)` ([`Potential`]): 0 on goals, `+inf` on
//! obstacles and on free cells cut off from every goal, strictly increasing in `u`, so it
//! descends exactly where `u` does. An `f64` holds it with full relative precision at any
//! distance: an absolute error `e` in `phi` is a relative error `e` in `1 - u`.
//!
//! # How: a march over scaled sub-problems ([`solve`])
//! Write `v = 1 - u`: harmonic, 1 on goals, 0 on obstacles. Two facts carry the method.
//! 1. *Linearity and the maximum principle.* On a set `U` of cells, `v` is a combination with
//!    non-negative weights of its values on the boundary of `U`. If those are known to a
//!    relative accuracy `d`, so is `v` everywhere in `U`, however small it is — no cancellation.
//! 2. *Far cells barely matter.* Setting the values beyond a cut to 0 lowers `v` inside by a
//!    harmonic function bounded by the values at the cut, so a cell whose value is far above
//!    those at the cut keeps its relative accuracy.
//!
//! The march keeps a set of known cells (at first the goals) and the frontier between them
//! and the rest. Each step takes the lowest potential on the frontier, `phi_ref`, and the
//! *band*: the unknown cells within some depth of the frontier cells within `ln(1e7)` of it.
//! On the band it solves for `w = v / exp(-phi_ref)`, with known neighbours as Dirichlet values
//! `exp(phi_ref - phi) <= 1` and obstacles and the cut at 0 — a plain, well-scaled problem. The
//! band is made deeper until `w` next to the cut is at most `1e-12` (each time as deep as the
//! rate at which its values fell says is needed, at least twice as deep: in open space, where
//! they fall slowly, the second try takes the rest of a small map; a band whose values next to
//! the cut are still above `1e-4` once its residual is down to `1e-8` is not solved further);
//! then every band cell with
//! `w >= 1e-7` becomes known with `phi = phi_ref - ln w`, an absolute error of about the
//! tolerance (`1e-14`) being a relative one below `1e-7`. The rest of the band is the next
//! band's starting guess. Errors add up along the march, not multiply: on the tests' references
//! (a closed form down to `exp(-2632)`, elimination in a cancellation-free form on small mazes)
//! `phi` is within `1e-6`, and the relative residual of every cell's equation stays below that.
//!
//! Each band is a symmetric M-matrix system. Where the map is thin (corridors, mazes), it is
//! solved first by sparse elimination in minimum-degree order in the cancellation-free
//! (Grassmann–Taksar–Heyman) form, which keeps every value's *relative* accuracy: such a band
//! accepts values down to `1e-150` of its scale (cut where it has fallen to `1e-160`), so it
//! spans 345 in `phi` instead of 16, each cell is solved about 1.15 times instead of 3, and no
//! cycles are needed. Along a corridor the fill stays about the cross-section; where the band
//! opens into a room the degrees grow, the elimination gives up, and the band is taken by
//! multigrid as below (it waits longer after each failure, and stops trying after four in a
//! row). A large band is split at its smallest layer near the middle (a layer of equal depth
//! separates the cells before it from those after): the two sides are eliminated at once, the
//! second on another core, then the layer; the result does not depend on whether the sides ran
//! at once.
//!
//! A multigrid band is solved by aggregation multigrid: blocks of the next
//! coarser grid split into their connected parts (so thin walls survive coarsening), Galerkin
//! coarse operators, K-cycles under flexible conjugate gradients. A cycle costs a few sweeps of
//! the band; a band takes at most about 20 cycles from scratch, 5 from the previous band's
//! values; each cell lies in about three bands. So the cost is linear in the map, a small
//! multiple of one multigrid solve of the plain problem (the benchmark compares it with 500
//! sweeps of SOR, whose result is flat in 99% of the cells).
//!
//! Alternatives set aside: Gauss–Seidel in the log domain (every iterate keeps relative
//! precision, but the far field's overall scale converges only as fast as plain Gauss–Seidel);
//! Newton's method in the log domain (its linear systems are convection-dominated and
//! non-symmetric); elimination in cancellation-free form (relative accuracy everywhere, used as
//! the reference in the tests, but super-linear, and still limited to `f64`'s range).
//!
//! # Soundness
//! A discrete harmonic function has no strict interior extrema: each free cell is the mean of
//! its neighbours, so unless all of them are equal (an exact tie that generic maps never
//! produce), one of them is strictly higher in `v`, strictly lower in `phi`. The tests check on
//! mazes and random maps, 2D and 3D, that *every* free cell connected to a goal has a strictly
//! lower neighbour, that its [`Potential::gradient`] is non-zero and points there, that
//! [`Potential::descend`] reaches a goal from every such cell without revisiting one, and that
//! no cell away from the boundary is a local extremum.
//!
//! # In the world
//! A [`GridFrame`] places a grid in world coordinates (a volume, or a planar slab for a mobile
//! base), and a [`HarmonicField`] couples a solved potential with its frame so a controller can
//! evaluate `phi` and its gradient at a Cartesian position (`PotentialKind::Harmonic`). The
//! occupancy of a frame's cells comes from a parry collision world (`crate::world`).
//!
//! # Replanning
//! A potential keeps the factors of its eliminated bands, in the march's order (its plan:
//! [`Potential::plan_bytes`], about 70 bytes a free cell on the mazes). Given the potential
//! before a change that only adds obstacles, [`solve`] takes the bands again in order: a band
//! nothing of which changed is copied; one whose boundary values all changed by the same factor
//! (to `1e-12`: what lies beyond a change a few cells on) is copied with `phi` offset, since a
//! band's values are linear and positive in its boundary values; one whose boundary values
//! changed otherwise is solved again with its stored factor (a substitution, no elimination);
//! one a single cell of which became an obstacle is solved around that cell with the same
//! factor (`x - (x_d / z_d) z`, `z` its response to a unit source at the cell, refused where
//! the subtraction would cost more than three digits); one whose own cells changed otherwise
//! is eliminated again without them. A taken band must still hold
//! its cut `1e-10` below the values it accepts, as a new band must. The replan does not first
//! search the grid for cells the change cut off: the first band holding one finds what it
//! accepted at 0 and cannot be taken. Whenever a band cannot be taken, the solve starts again
//! with that search, takes the bands again up to that one, and marches on from there. For other changes (obstacles removed, goals moved) [`solve`] keeps the
//! cells the change cannot have moved by more than `1e-12` relative (by fact 2, those far below
//! it in `phi`) and starts the rest from their old values, its first multigrid band as deep as
//! the old solve's first one had to be.
//!
//! # Example
//! ```
//! use cb_services::harmonic::{self, Cell, Dims, SolverConfig};
//!
//! // A 64 x 64 maze of one-cell corridors, goal at (1, 1).
//! let grid = harmonic::maps::maze(Dims::new_2d(64, 64)?, 1, 1, 7)?;
//! let potential = harmonic::solve(&grid, &SolverConfig::default(), None)?;
//! let far = potential.values().iter().filter(|p| p.is_finite()).fold(0.0, |a: f64, &b| a.max(b));
//! assert!(far > 745.0, "1 - u = exp(-{far}) is below the smallest f64");
//! assert_eq!(potential.usable_fraction(), 1.0);
//! let path = potential.descend(Cell::xy(61, 61))?;
//! assert_eq!(path.last(), Some(&Cell::xy(1, 1)));
//! # Ok::<(), harmonic::HarmonicError>(())
//! ```

mod eliminate;
mod field;
mod grid;
pub mod maps;
mod multigrid;
mod potential;
mod solve;
mod sor;

pub use field::{GridFrame, HarmonicField};
pub use grid::{Cell, CellState, Dims, Grid, MAX_CELLS};
pub use potential::Potential;
pub use solve::{SolveStats, SolverConfig, solve};
pub use sor::{SorConfig, SorSolution, sor};

/// Why a grid, a setting, a solve or a query was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum HarmonicError {
    #[error("grid extents must be at least 1, got {nx} x {ny} x {nz}")]
    EmptyDimension { nx: usize, ny: usize, nz: usize },
    #[error("a {nx} x {ny} x {nz} grid has more than {max} cells", max = MAX_CELLS)]
    TooManyCells { nx: usize, ny: usize, nz: usize },
    #[error("expected one entry per cell ({expected}), got {got}")]
    LengthMismatch { expected: usize, got: usize },
    #[error("the grid has no goal cell")]
    NoGoal,
    #[error("goal {cell} is inside an obstacle")]
    GoalInObstacle { cell: Cell },
    #[error("cell {cell} is outside the grid")]
    OutOfBounds { cell: Cell },
    #[error("point {point:?} is outside the grid")]
    PointOutside { point: [f64; 3] },
    #[error("cell {cell} is inside an obstacle")]
    InObstacle { cell: Cell },
    #[error("cell {cell} is cut off from every goal: there is no path")]
    Unreachable { cell: Cell },
    #[error("descent stalled at cell {cell}: no neighbour is lower")]
    Stalled { cell: Cell },
    #[error("the warm start is for a {got:?} grid, this grid is {expected:?}")]
    ShapeMismatch {
        expected: [usize; 3],
        got: [usize; 3],
    },
    #[error(
        "a {frame:?} frame of rank {frame_rank} does not fit a {grid:?} grid of rank {grid_rank}"
    )]
    FrameMismatch {
        frame: [usize; 3],
        frame_rank: usize,
        grid: [usize; 3],
        grid_rank: usize,
    },
    #[error("{name} is out of range, got {value}")]
    InvalidSetting { name: &'static str, value: f64 },
    #[error("a {shape:?} grid is too small for this map")]
    MapTooSmall { shape: [usize; 3] },
    #[error("a sub-problem did not converge: residual {residual:e} after {cycles} cycles")]
    NotConverged { residual: f64, cycles: usize },
}

/// Which cells are free and connected to a goal (through face neighbours), or goals.
pub(crate) fn reachable(grid: &Grid) -> Vec<bool> {
    let dims = grid.dims();
    let cells = grid.cells();
    let mut seen: Vec<bool> = cells.iter().map(|&c| c == CellState::Goal).collect();
    let mut queue: Vec<u32> = (0..cells.len() as u32)
        .filter(|&i| seen[i as usize])
        .collect();
    let mut head = 0;
    while head < queue.len() {
        let i = queue[head] as usize;
        head += 1;
        dims.for_each_neighbour(i, |_, j| {
            if !seen[j] && cells[j] == CellState::Free {
                seen[j] = true;
                queue.push(j as u32);
            }
        });
    }
    seen
}

#[cfg(test)]
mod tests;
