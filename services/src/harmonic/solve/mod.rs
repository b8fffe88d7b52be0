//! The solver: a march over scaled Dirichlet sub-problems ("bands"), each solved by aggregation
//! multigrid, that keeps every cell's relative accuracy (see the module documentation of
//! [`crate::harmonic`] for the argument).

use std::cell::RefCell;
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::sync::{Arc, mpsc};

use super::eliminate::{Eliminator, TooDense};
use super::multigrid::Multigrid;

mod band;
mod config;
mod replan;

use super::{CellState, Dims, Grid, HarmonicError, Potential};
use band::{Band, felt};
pub use config::{SolveStats, SolverConfig};
pub(crate) use replan::Plan;
use replan::PlannedBand;

/// Band values at or above this (relative to the band's largest boundary value, 1) are
/// accepted: their absolute error, about the tolerance, is a relative error below `1e-7` of
/// that.
const ACCEPT: f64 = 1e-7;
/// Frontier cells within this of the lowest potential seed a band (`ln(1 / ACCEPT)`): cells
/// next to higher ones would fall below [`ACCEPT`] anyway.
const SEED_WINDOW: f64 = 16.118_095_650_958_32;
/// The smallest band depth tried, in cells from the frontier.
const MIN_DEPTH: usize = 8;
/// The first band depth tried.
const START_DEPTH: usize = 32;
/// What an eliminated band accepts (relative to its largest boundary value): elimination keeps
/// every value's relative accuracy, so only the cut and `f64`'s range bound how deep it goes.
const DEEP_ACCEPT: f64 = 1e-150;
/// Frontier cells within this of the lowest potential seed an eliminated band.
const DEEP_SEED_WINDOW: f64 = 345.387_763_949_107;
/// Where an eliminated band may be cut: the cut lowers the accepted values by at most this,
/// `1e-10` of the smallest of them.
const DEEP_CUT: f64 = 1e-160;
/// The first depth of an eliminated band, and the smallest tried.
const DEEP_START_DEPTH: usize = 128;
/// The depth of the trial band eliminated first while elimination has not yet succeeded in a
/// row: cheap, and in open space it gives up as surely as a deep band would.
const TRIAL_DEPTH: usize = 24;
/// A multigrid band whose residual is down to this (relative to its scale, 1) and whose values
/// next to the cut are still above [`FELT_FAR_ABOVE`] is not finished: it is made deeper. The
/// values' error is then far below their distance from the cut (`1e-12`).
const EARLY_RESIDUAL: f64 = 1e-8;
/// See [`EARLY_RESIDUAL`].
const FELT_FAR_ABOVE: f64 = 1e-4;
/// After this many eliminations given up in a row, the march stops trying them.
const DEEP_GIVE_UP: u32 = 4;

const UNKNOWN: u8 = 0;
const KNOWN: u8 = 1;
const OUTSIDE: u8 = 2;

/// In [`March::local`], a known cell already among the inputs of the band being built.
const INPUT: u32 = u32::MAX - 1;

/// A frontier cell in the min-heap of potentials.
#[derive(Clone, Copy, Debug)]
struct Front {
    phi: f64,
    cell: u32,
}

impl PartialEq for Front {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Front {}
impl PartialOrd for Front {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Front {
    fn cmp(&self, other: &Self) -> Ordering {
        // Reversed: the lowest potential on top.
        other
            .phi
            .total_cmp(&self.phi)
            .then(other.cell.cmp(&self.cell))
    }
}

/// Solves for the harmonic potential of `grid` (see the module documentation of
/// [`crate::harmonic`]).
///
/// With `warm_start`, a potential of a grid of the same shape (typically the same world before
/// a small change). If the only changes are new obstacles, the old solve's eliminated bands
/// are taken again in order: copied where nothing they depend on changed, solved again with
/// their stored factors where only their boundary values did, eliminated again where their
/// own cells changed. Otherwise (or from where that stops), cells whose value the change
/// cannot have moved by more than `1e-12` relative are kept as they are, and every band starts
/// from the old values.
pub fn solve(
    grid: &Grid,
    config: &SolverConfig,
    warm_start: Option<&Potential>,
) -> Result<Potential, HarmonicError> {
    let dims = grid.dims();
    if let Some(w) = warm_start
        && w.grid().dims() != dims
    {
        return Err(HarmonicError::ShapeMismatch {
            expected: dims.shape(),
            got: w.grid().dims().shape(),
        });
    }
    let replanned = warm_start.and_then(|w| March::replanned(grid, config, w));
    let march = match replanned {
        Some(march) => march,
        None => {
            let mut march = March::new(grid, config);
            if let Some(w) = warm_start
                && !march.replay(w, grid)
            {
                march.keep_from(w, grid);
                if let Some(depth) = w.plan().first_depth {
                    march.depth_limit = depth;
                }
            }
            march.run()?;
            march
        }
    };
    // Every free cell the march reached became known from unknown, and only those have a
    // finite potential.
    let reachable = march.admitted - march.unknown;
    let (phi, mut stats, plan) = march.finish();
    debug_assert_eq!(
        reachable,
        phi.iter()
            .zip(grid.cells())
            .filter(|&(p, &c)| c == CellState::Free && p.is_finite())
            .count()
    );
    stats.work = if reachable > 0 {
        stats.work / reachable as f64
    } else {
        0.0
    };
    Ok(Potential::new(grid.clone(), phi, stats, Arc::new(plan)))
}

/// A march's buffers as the last solve on this thread left them, for the next one: a new
/// buffer of a grid's size comes from the system as fresh pages, and touching them cost the
/// 64³ maze's solve 3–5% of its time (1.45 k page faults a solve). The eliminator keeps its
/// helper thread too. Held per thread, as large as the largest grid the thread solved.
#[derive(Default)]
struct Spare {
    status: Vec<u8>,
    local: Vec<u32>,
    guess: Vec<f64>,
    heap: BinaryHeap<Front>,
    eliminator: Eliminator,
}

thread_local! {
    static SPARE: RefCell<Spare> = RefCell::default();
}

impl Spare {
    /// This thread's spare buffers (none if a solve on it has them, or never gave them back).
    fn take() -> Self {
        SPARE.with_borrow_mut(std::mem::take)
    }

    fn keep(self) {
        SPARE.set(self);
    }
}

/// The state of the march: what is known, the frontier, the guesses for the rest.
struct March<'a> {
    dims: Dims,
    config: &'a SolverConfig,
    status: Vec<u8>,
    phi: Vec<f64>,
    /// The guesses of unknown cells (`+inf`: none), filled when the first is made (a replan
    /// that takes every band again makes none).
    guess: Vec<f64>,
    unknown: usize,
    /// The free cells the march was given (unknown at its start), of the grid's `free_cells`.
    admitted: usize,
    free_cells: usize,
    heap: BinaryHeap<Front>,
    stats: SolveStats,
    /// The band index of each cell in the current band, `u32::MAX` elsewhere (and [`INPUT`]
    /// for the band's inputs while it is built).
    local: Vec<u32>,
    depth_limit: usize,
    /// The depth of the next eliminated band.
    deep_limit: usize,
    /// Eliminations given up in a row, and march steps to take by multigrid before the next try.
    deep_failures: u32,
    deep_skip: usize,
    eliminator: Eliminator,
    /// The eliminated bands so far; `recording` until the first multigrid band.
    plan: Plan,
    recording: bool,
    /// The bands the march recorded, finished on the other core: see [`Recorder`].
    recorder: Recorder,
}

/// The march's eliminated bands on their way into the plan. Trimming a band's factor and
/// sorting its accepted cells (4% of the 64³ maze's solve on the solve's thread) are done by
/// the eliminator's other core between the sides it eliminates, while this one builds and
/// accepts bands; each comes back numbered, and the plan takes them in order when the march
/// ends.
struct Recorder {
    sender: Option<mpsc::Sender<(usize, PlannedBand)>>,
    receiver: mpsc::Receiver<(usize, PlannedBand)>,
    sent: usize,
}

impl Recorder {
    fn new() -> Self {
        let (sender, receiver) = mpsc::channel();
        Self {
            sender: Some(sender),
            receiver,
            sent: 0,
        }
    }

    /// `band`, finished by `eliminator`'s other core (or here if it has none).
    fn record(&mut self, band: PendingBand, eliminator: &mut Eliminator) {
        let Some(sender) = self.sender.clone() else {
            return;
        };
        let k = self.sent;
        self.sent += 1;
        eliminator.chore(Box::new(move || {
            // The receiver is gone only if the solve failed.
            let _ = sender.send((k, band.into_planned()));
        }));
    }

    /// Waits for every band recorded and adds them to `plan`, in order. A band lost (its
    /// chore dropped by a helper thread that panicked) ends the plan there: a plan is any
    /// prefix of the march's eliminated bands.
    fn finish(&mut self, plan: &mut Plan) {
        self.sender = None;
        let mut bands: Vec<(usize, PlannedBand)> = self.receiver.iter().collect();
        bands.sort_unstable_by_key(|&(k, _)| k);
        for (expected, (k, band)) in bands.into_iter().enumerate() {
            if k != expected {
                break;
            }
            plan.bands.push(Arc::new(band));
        }
    }
}

/// An eliminated band taken for the plan, before its factor is trimmed and its accepted cells
/// sorted.
struct PendingBand {
    phi_ref: f64,
    cells: Vec<u32>,
    accepted: Vec<bool>,
    /// The known cells next to it, each once.
    inputs: Vec<u32>,
    factor: super::eliminate::Factor,
}

impl PendingBand {
    fn into_planned(self) -> PlannedBand {
        let Self {
            phi_ref,
            cells,
            accepted,
            inputs,
            mut factor,
        } = self;
        factor.shrink_to_fit();
        PlannedBand::new(phi_ref, cells, accepted, inputs, Arc::new(factor), None)
    }
}

impl<'a> March<'a> {
    /// The march over every free cell: those not connected to a goal are never reached (the
    /// march ends when its frontier does) and stay infinite.
    fn new(grid: &Grid, config: &'a SolverConfig) -> Self {
        Self::with_reach(grid, config, None)
    }

    /// The march over the free cells `reach` admits (at least those connected to a goal), or
    /// over every free cell.
    fn with_reach(
        grid: &Grid,
        config: &'a SolverConfig,
        reach: Option<&dyn Fn(usize) -> bool>,
    ) -> Self {
        let dims = grid.dims();
        let n = dims.len();
        let Spare {
            mut status,
            mut local,
            mut guess,
            mut heap,
            eliminator,
        } = Spare::take();
        status.clear();
        status.resize(n, OUTSIDE);
        local.clear();
        local.resize(n, u32::MAX);
        guess.clear();
        heap.clear();
        let mut phi = vec![f64::INFINITY; n];
        let (mut unknown, mut free_cells) = (0, 0);
        for (i, &c) in grid.cells().iter().enumerate() {
            if c == CellState::Goal {
                status[i] = KNOWN;
                phi[i] = 0.0;
            } else if c == CellState::Free {
                free_cells += 1;
                if reach.is_none_or(|reach| reach(i)) {
                    status[i] = UNKNOWN;
                    unknown += 1;
                }
            }
        }
        Self {
            dims,
            config,
            status,
            phi,
            guess,
            unknown,
            admitted: unknown,
            free_cells,
            heap,
            stats: SolveStats::default(),
            local,
            depth_limit: START_DEPTH,
            deep_limit: DEEP_START_DEPTH,
            deep_failures: 0,
            deep_skip: if config.elimination() { 0 } else { usize::MAX },
            eliminator,
            plan: Plan::default(),
            recording: true,
            recorder: Recorder::new(),
        }
    }

    /// Gives this thread the march's buffers back for its next solve; returns the potential's
    /// values, the statistics and the plan.
    fn finish(self) -> (Vec<f64>, SolveStats, Plan) {
        let Self {
            status,
            phi,
            guess,
            heap,
            stats,
            local,
            eliminator,
            mut plan,
            admitted,
            free_cells,
            unknown,
            ..
        } = self;
        plan.reached_every_free_cell = admitted == free_cells && unknown == 0;
        Spare {
            status,
            local,
            guess,
            heap,
            eliminator,
        }
        .keep();
        (phi, stats, plan)
    }

    fn set_guess(&mut self, i: usize, phi: f64) {
        if self.guess.is_empty() {
            self.guess.resize(self.dims.len(), f64::INFINITY);
        }
        self.guess[i] = phi;
    }

    fn guess_of(&self, i: usize) -> f64 {
        self.guess.get(i).copied().unwrap_or(f64::INFINITY)
    }

    /// Takes the old values as guesses, and keeps those the changes cannot have moved.
    ///
    /// With `v = 1 - u` (so `phi = -ln v`):
    /// - New obstacles `C` lower `v` by a harmonic function bounded by the old `v` on `C`
    ///   (maximum principle): the relative change at `x` is at most `exp(phi(x) - min_C phi)`.
    /// - Removed obstacles `C` raise `v` at `x` by at most the largest new value on `C`. A walk
    ///   from `c` in `C` that reaches a goal leaves `C` for the last time to an old free
    ///   neighbour `j`, and then reaches the goal with probability `v(j)`; so the new value at
    ///   `c` is at most the expected time the walk spends in `C`, times the largest such
    ///   `v(j)`. That time is at most `|C|` times the expected visits to one cell, which is its
    ///   degree times its effective resistance to the boundary: at most `2 * rank` times its
    ///   distance to the outside of the grid, below the smallest extent.
    /// - A changed goal can move everything.
    ///
    /// Cells whose bound is below the cut (`1e-12`) are kept, the others start from their old
    /// values.
    fn keep_from(&mut self, old: &Potential, grid: &Grid) {
        let old_phi = old.values();
        let mut added_low = f64::INFINITY;
        let mut removed_low = f64::INFINITY;
        let mut removed = 0usize;
        for (i, (&was, &is)) in old.grid().cells().iter().zip(grid.cells()).enumerate() {
            match (was, is) {
                _ if was == is => {}
                (CellState::Goal, _) | (_, CellState::Goal) => added_low = f64::NEG_INFINITY,
                (CellState::Free, _) => added_low = added_low.min(old_phi[i]),
                _ => {
                    removed += 1;
                    self.dims.for_each_neighbour(i, |_, j| {
                        if old.grid().cells()[j] == CellState::Free {
                            removed_low = removed_low.min(old_phi[j]);
                        }
                    });
                }
            }
        }
        let shape = self.dims.shape();
        let smallest_extent = shape[..self.dims.rank()].iter().min().copied().unwrap_or(1);
        let visits = (removed.max(1) * 2 * self.dims.rank() * smallest_extent) as f64;
        let limit = added_low.min(removed_low - visits.ln());
        let keep_below = limit + self.config.cut().ln();
        for (i, &p) in old_phi.iter().enumerate() {
            if self.status[i] != UNKNOWN || !p.is_finite() {
                continue;
            }
            if p < keep_below {
                self.status[i] = KNOWN;
                self.phi[i] = p;
                self.unknown -= 1;
                self.stats.kept += 1;
            } else {
                self.set_guess(i, p);
            }
        }
    }

    fn has_unknown_neighbour(&self, i: usize) -> bool {
        let mut any = false;
        self.dims
            .for_each_neighbour(i, |_, j| any |= self.status[j] == UNKNOWN);
        any
    }

    fn key(&self, i: usize) -> [u32; 3] {
        let [nx, ny, _] = self.dims.shape();
        [
            (i % nx) as u32,
            ((i / nx) % ny) as u32,
            (i / (nx * ny)) as u32,
        ]
    }

    /// The march from where it stands to its end.
    fn run(&mut self) -> Result<(), HarmonicError> {
        let marched = self.march();
        self.recorder.finish(&mut self.plan);
        marched
    }

    fn march(&mut self) -> Result<(), HarmonicError> {
        if self.unknown == 0 {
            return Ok(());
        }
        for i in 0..self.dims.len() {
            if self.status[i] == KNOWN && self.has_unknown_neighbour(i) {
                self.heap.push(Front {
                    phi: self.phi[i],
                    cell: i as u32,
                });
            }
        }
        let mut seeds = Vec::new();
        let mut band = Band::default();
        while self.unknown > 0 {
            // The lowest frontier cell still next to unknown space sets the band's scale.
            let phi_ref = loop {
                let Some(top) = self.heap.peek().copied() else {
                    // Nothing known borders what is left: it is not connected to a goal.
                    return Ok(());
                };
                if self.has_unknown_neighbour(top.cell as usize) {
                    break top.phi;
                }
                self.heap.pop();
            };
            if self.deep_skip == 0 {
                self.take_seeds(phi_ref + DEEP_SEED_WINDOW, &mut seeds);
                if self.eliminated_band(&seeds, phi_ref, &mut band) {
                    self.deep_failures = 0;
                    self.accept(&band, phi_ref, &seeds, DEEP_ACCEPT, DEEP_CUT);
                    if self.recording {
                        let pending = PendingBand {
                            phi_ref,
                            cells: band.cells.clone(),
                            accepted: band.x.iter().map(|&x| x >= DEEP_ACCEPT).collect(),
                            inputs: band.inputs.clone(),
                            factor: self.eliminator.take_factor(),
                        };
                        self.recorder.record(pending, &mut self.eliminator);
                    }
                    continue;
                }
                self.deep_failures += 1;
                self.deep_skip = if self.deep_failures >= DEEP_GIVE_UP {
                    usize::MAX
                } else {
                    1 << (2 * self.deep_failures)
                };
                // Back to the frontier: the multigrid band seeds from a narrower window.
                for &c in &seeds {
                    self.heap.push(Front {
                        phi: self.phi[c as usize],
                        cell: c,
                    });
                }
            }
            self.deep_skip = self.deep_skip.saturating_sub(1);
            self.recording = false;
            self.take_seeds(phi_ref + SEED_WINDOW, &mut seeds);
            loop {
                self.build_band(&seeds, phi_ref, self.depth_limit, true, &mut band);
                self.solve_band(&mut band)?;
                if band.felt() <= self.config.cut() {
                    break;
                }
                // Too shallow: the cut is still felt. Keep the values as a start, go deeper.
                self.forget(&band, phi_ref);
                self.depth_limit = deeper(self.depth_limit, band.felt(), self.config.cut());
            }
            self.plan.first_depth.get_or_insert(self.depth_limit);
            let deepest = self.accept(&band, phi_ref, &seeds, ACCEPT, self.config.cut());
            // The next band needs about as much depth as this one's values reached.
            self.depth_limit = MIN_DEPTH.max((deepest * 3).div_ceil(2) + 2);
        }
        Ok(())
    }

    /// Pops the frontier cells up to `window` that are still next to unknown space.
    fn take_seeds(&mut self, window: f64, seeds: &mut Vec<u32>) {
        seeds.clear();
        while let Some(top) = self.heap.peek().copied() {
            if top.phi > window {
                break;
            }
            self.heap.pop();
            if self.has_unknown_neighbour(top.cell as usize) {
                seeds.push(top.cell);
            }
        }
    }

    /// Solves a band by elimination, deep enough that the cut is not felt above
    /// [`DEEP_CUT`]. False if the band's graph is too dense for it (nothing is changed then).
    fn eliminated_band(&mut self, seeds: &[u32], phi_ref: f64, band: &mut Band) -> bool {
        let degree = (2 * self.dims.rank()) as f64;
        if self.deep_failures > 0 || self.stats.eliminated_bands == 0 {
            self.build_band(seeds, phi_ref, TRIAL_DEPTH, false, band);
            let a = &band.matrix;
            let trial = self
                .eliminator
                .solve(&a.ptr, &a.col, degree, &band.b, &mut band.x, None);
            for &i in &band.cells {
                self.local[i as usize] = u32::MAX;
            }
            if trial.is_err() {
                return false;
            }
        }
        loop {
            self.build_band(seeds, phi_ref, self.deep_limit, false, band);
            let a = &band.matrix;
            let separator = super::eliminate::separator(&band.depth);
            let split = separator.is_some();
            match self
                .eliminator
                .solve(&a.ptr, &a.col, degree, &band.b, &mut band.x, separator)
            {
                Ok(_) => {}
                Err(TooDense) => {
                    for &i in &band.cells {
                        self.local[i as usize] = u32::MAX;
                    }
                    return false;
                }
            }
            self.stats.bands += 1;
            self.stats.eliminated_bands += 1;
            self.stats.split_bands += usize::from(split);
            self.stats.work += band.cells.len() as f64;
            if band.felt() <= DEEP_CUT {
                break;
            }
            for &i in &band.cells {
                self.local[i as usize] = u32::MAX;
            }
            self.deep_limit *= 2;
        }
        let deepest = band
            .depth
            .iter()
            .zip(&band.x)
            .filter(|&(_, &x)| x > DEEP_CUT)
            .fold(0, |m, (&d, _)| m.max(d as usize));
        self.deep_limit = DEEP_START_DEPTH.max((deepest * 17).div_ceil(16) + 2);
        true
    }

    fn solve_band(&mut self, band: &mut Band) -> Result<(), HarmonicError> {
        let degree = (2 * self.dims.rank()) as f64;
        let keys = band.cells.iter().map(|&i| self.key(i as usize)).collect();
        let mut mg = Multigrid::new(std::mem::take(&mut band.matrix), keys);
        // Once the values next to the cut are known to be far above it, the band will be made
        // deeper whatever the last digits: it is left there, its values the next one's start.
        let touches = &band.touches_cut;
        let felt_far_above = |x: &[f64]| felt(x, touches) > FELT_FAR_ABOVE;
        let outcome = mg.solve_unless(
            &band.b,
            &mut band.x,
            self.config.tolerance() * degree,
            self.config.max_cycles(),
            (EARLY_RESIDUAL * degree, &felt_far_above),
        );
        let residual = outcome.residual / degree;
        self.stats.cycles += outcome.iterations;
        self.stats.bands += 1;
        self.stats.work += band.cells.len() as f64;
        if outcome.stopped {
            return Ok(());
        }
        self.stats.max_band_residual = self.stats.max_band_residual.max(residual);
        if residual <= 10.0 * self.config.tolerance() {
            Ok(())
        } else {
            Err(HarmonicError::NotConverged {
                residual,
                cycles: outcome.iterations,
            })
        }
    }
}

/// The depth to try after a band `depth` deep felt its cut at `felt` (above `cut`): where the
/// values, falling exponentially at the rate this band's did, would be below `cut`, and a
/// quarter more; at least twice as deep. In open space, where they fall slowly, that takes the
/// rest of the map at once rather than doubling the depth several times over.
fn deeper(depth: usize, felt: f64, cut: f64) -> usize {
    let factor = if felt > 0.0 && felt < 1.0 {
        (1.25 * cut.ln() / felt.ln()).max(2.0)
    } else {
        2.0
    };
    // A band cannot be deeper than the map has cells.
    (depth as f64 * factor).min(u32::MAX as f64) as usize
}

/// `cells` sorted, each once.
fn distinct(cells: &[u32]) -> Vec<u32> {
    let mut v = cells.to_vec();
    v.sort_unstable();
    v.dedup();
    v
}

#[cfg(test)]
mod tests;
