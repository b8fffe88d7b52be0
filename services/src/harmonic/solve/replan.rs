//! Replanning from a potential's plan: the bands of the solve before a change taken again in
//! order (see the module documentation of [`crate::harmonic`], Replanning).

use std::sync::Arc;

use super::{Band, DEEP_ACCEPT, DEEP_CUT, KNOWN, March, UNKNOWN, distinct};
use crate::harmonic::eliminate::Factor;
use crate::harmonic::{CellState, Grid, Potential, SolverConfig};

/// How a solve went, band by band, kept with its potential for replanning: the eliminated
/// bands in order, each with its factor, up to the first band solved by multigrid.
#[derive(Debug, Default)]
pub(crate) struct Plan {
    pub(super) bands: Vec<Arc<PlannedBand>>,
    /// How deep the first multigrid band had to be: where a replan's first one starts (a goal
    /// moved a little needs about as much depth), instead of being found too shallow again.
    pub(super) first_depth: Option<usize>,
    /// Whether the solve reached every free cell of its grid (none is cut off from the goals):
    /// a replan then takes every free cell as reached without reading the old values.
    pub(super) reached_every_free_cell: bool,
}

impl Plan {
    /// Bytes held by the factors and cell lists.
    pub(crate) fn bytes(&self) -> usize {
        self.bands
            .iter()
            .map(|b| b.factor.bytes() + 5 * b.cells.len() + 4 * b.kept.len())
            .sum()
    }
}

/// One eliminated band of a [`Plan`].
#[derive(Debug)]
pub(super) struct PlannedBand {
    pub(super) phi_ref: f64,
    /// The band's cells, in its local order.
    pub(super) cells: Vec<u32>,
    /// Which of them the band accepted.
    pub(super) accepted: Vec<bool>,
    /// The accepted cells in grid order: a copy of the band then walks every array forward.
    kept: Vec<u32>,
    /// The known cells next to it (once each): what its values depend on.
    pub(super) inputs: Vec<u32>,
    pub(super) factor: Arc<Factor>,
    /// A cell of the band that has since become an obstacle, solved around with the same
    /// factor (see [`PlannedBand::solve`]).
    pub(super) deleted: Option<Deleted>,
}

/// A band cell an obstacle now fills: its local index, and the band's response to a unit
/// source there, `z = A^-1 e`.
#[derive(Debug)]
pub(super) struct Deleted {
    local: u32,
    z: Vec<f64>,
}

impl PlannedBand {
    /// A band of a plan, as eliminated (or solved around `deleted`).
    pub(super) fn new(
        phi_ref: f64,
        cells: Vec<u32>,
        accepted: Vec<bool>,
        inputs: Vec<u32>,
        factor: Arc<Factor>,
        deleted: Option<Deleted>,
    ) -> Self {
        let mut kept: Vec<u32> = cells
            .iter()
            .zip(&accepted)
            .filter_map(|(&c, &a)| a.then_some(c))
            .collect();
        kept.sort_unstable();
        Self {
            phi_ref,
            cells,
            accepted,
            kept,
            inputs,
            factor,
            deleted,
        }
    }

    /// Solves the band for the right-hand side `b` (overwritten) into `x`. With a deleted
    /// cell, the solution of the band without it: `x - (x_d / z_d) z` is the vector that is 0
    /// at `d` and meets every other row. That subtracts, so it is refused (false) where it
    /// would lose more than three digits of an accepted value: there, and for a cell the
    /// obstacle cut off (whose value falls to 0), the band must be eliminated again.
    fn solve(&self, b: &mut [f64], x: &mut [f64]) -> bool {
        self.factor.substitute(b, x);
        let Some(Deleted { local, z }) = &self.deleted else {
            return true;
        };
        let d = *local as usize;
        let alpha = x[d] / z[d];
        for k in 0..x.len() {
            let corrected = x[k] - alpha * z[k];
            // Written so that a NaN refuses too.
            let keeps_digits = corrected >= 1e-3 * x[k];
            if self.accepted[k] && !keeps_digits {
                return false;
            }
            x[k] = corrected.max(0.0);
        }
        x[d] = 0.0;
        true
    }
}

/// See [`March::input_change`].
pub(super) enum InputChange {
    None,
    Shift(f64),
    Other,
}

/// The cells whose value or state a replan changed: a flag per cell.
pub(super) struct Dirty {
    flags: Vec<bool>,
}

impl Dirty {
    fn mark(&mut self, i: usize) {
        self.flags[i] = true;
    }
}

impl<'a> March<'a> {
    /// The whole potential by [`March::replay`] alone, without searching the grid for the
    /// cells a change cut off: the cells the old potential reached are taken as reached. If a
    /// new obstacle did cut some off, the band that holds the first of them finds its accepted
    /// values at 0 (nothing feeds them any more), the replay stops, and this gives `None`: the
    /// caller solves with the search. `None` too if the replay stops for any other reason.
    pub(super) fn replanned(
        grid: &Grid,
        config: &'a SolverConfig,
        old: &Potential,
    ) -> Option<Self> {
        if old.plan().bands.is_empty() || old.grid().dims() != grid.dims() {
            return None;
        }
        // Asked only of the cells free in the new grid: those the old potential reached.
        let old_phi = old.values();
        // Only new obstacles are replanned (the replay refuses any other change), so every
        // free cell of the new grid was free before, and reached if every one was.
        let mut march = if old.plan().reached_every_free_cell {
            Self::new(grid, config)
        } else {
            Self::with_reach(grid, config, Some(&|i| old_phi[i].is_finite()))
        };
        if march.replay(old, grid) && march.unknown == 0 {
            return Some(march);
        }
        // The solve starts again, with these buffers.
        march.finish();
        None
    }

    /// Replans from `old`'s plan when the only changes are new obstacles: its bands are taken
    /// again in order, each copied where nothing it depends on changed, solved again with its
    /// stored factor where only its boundary values did, and eliminated again where its own
    /// cells changed. Stops at the first band it cannot take (the plan's end, a band that no
    /// longer separates what it accepted from its cut as well as it did, or one too dense);
    /// the march goes on from there, the old values as guesses. False if nothing was taken
    /// (other changes, or no plan).
    pub(super) fn replay(&mut self, old: &Potential, grid: &Grid) -> bool {
        let plan = old.plan();
        if plan.bands.is_empty() {
            return false;
        }
        let old_phi = old.values();
        let n = self.dims.len();
        let mut dirty = Dirty {
            flags: vec![false; n],
        };
        let cells = old.grid().cells().iter().zip(grid.cells());
        for (i, (&was, &is)) in cells.enumerate() {
            if was == is {
                continue;
            }
            if (was, is) != (CellState::Free, CellState::Obstacle) {
                return false;
            }
            dirty.mark(i);
        }
        let degree = (2 * self.dims.rank()) as f64;
        // A band's own cells can have changed only by the new obstacles (or what they cut
        // off): the cells a replay changes are ones earlier bands accepted, never one of a
        // later band's.
        let own_changed: Vec<bool> = plan
            .bands
            .iter()
            .map(|b| b.cells.iter().any(|&c| dirty.flags[c as usize]))
            .collect();
        let mut band = Band::default();
        let mut taken = 0;
        for (planned, &own) in plan.bands.iter().zip(&own_changed) {
            let outcome = if own {
                self.deleted(planned, &mut band, old_phi, &mut dirty)
                    .or_else(|| self.rebuilt(planned, &mut band, degree, old_phi, &mut dirty))
            } else {
                match self.input_change(planned, old_phi, &dirty) {
                    InputChange::None => {
                        self.know_all(&planned.kept, |c| old_phi[c]);
                        self.stats.kept += planned.kept.len();
                        Some(Arc::clone(planned))
                    }
                    InputChange::Shift(delta) => {
                        // Every input's value changed by the same factor, so the band's did
                        // too (it is linear and positive in them): only phi's offset moves.
                        self.know_all(&planned.kept, |c| old_phi[c] + delta);
                        for &c in &planned.kept {
                            dirty.mark(c as usize);
                        }
                        self.stats.shifted_bands += 1;
                        Some(Arc::clone(planned))
                    }
                    InputChange::Other => {
                        for (k, &c) in planned.cells.iter().enumerate() {
                            self.local[c as usize] = k as u32;
                        }
                        self.boundary(planned, &mut band);
                        band.x.resize(planned.cells.len(), 0.0);
                        let solved = planned.solve(&mut band.b, &mut band.x);
                        let (phi_ref, cells) = (planned.phi_ref, &planned.cells);
                        let taken = solved
                            && self.take_band(
                                phi_ref,
                                cells,
                                &planned.accepted,
                                &band,
                                old_phi,
                                &mut dirty,
                            );
                        for &c in &planned.cells {
                            self.local[c as usize] = u32::MAX;
                        }
                        if taken {
                            Some(Arc::clone(planned))
                        } else if solved {
                            None
                        } else {
                            self.rebuilt(planned, &mut band, degree, old_phi, &mut dirty)
                        }
                    }
                }
            };
            let Some(taken_band) = outcome else { break };
            self.plan.bands.push(taken_band);
            taken += 1;
        }
        self.stats.reused_bands += taken;
        if self.unknown > 0 {
            // The march goes on from here: the old values are its start.
            for (i, &p) in old_phi.iter().enumerate() {
                if self.status[i] == UNKNOWN {
                    self.set_guess(i, p);
                }
            }
        }
        taken > 0
    }

    /// How a planned band's inputs changed in the replan so far: not at all, all by the same
    /// offset in `phi` (to `1e-12`: a relative change of that much in every value), or
    /// otherwise.
    fn input_change(&self, planned: &PlannedBand, old_phi: &[f64], dirty: &Dirty) -> InputChange {
        if !planned.inputs.iter().any(|&j| dirty.flags[j as usize]) {
            return InputChange::None;
        }
        let (mut low, mut high) = (f64::INFINITY, f64::NEG_INFINITY);
        for &j in &planned.inputs {
            let j = j as usize;
            if self.status[j] != KNOWN {
                return InputChange::Other;
            }
            let d = self.phi[j] - old_phi[j];
            low = low.min(d);
            high = high.max(d);
        }
        if high - low <= 1e-12 {
            InputChange::Shift(0.5 * (low + high))
        } else {
            InputChange::Other
        }
    }

    /// [`know`](Self::know) for each of `cells`, with the potential `phi` gives it.
    fn know_all(&mut self, cells: &[u32], phi: impl Fn(usize) -> f64) {
        let mut known = 0;
        for &c in cells {
            let c = c as usize;
            if self.status[c] == UNKNOWN {
                self.status[c] = KNOWN;
                self.phi[c] = phi(c);
                known += 1;
            }
        }
        self.unknown -= known;
    }

    /// A cell becomes known with potential `phi`.
    fn know(&mut self, i: usize, phi: f64) {
        if self.status[i] == UNKNOWN {
            self.status[i] = KNOWN;
            self.phi[i] = phi;
            self.unknown -= 1;
        }
    }

    /// The right-hand side of a planned band (its cells marked in `local`) from the values
    /// known now, and whether each cell touches the cut.
    fn boundary(&self, planned: &PlannedBand, band: &mut Band) {
        band.b.clear();
        band.touches_cut.clear();
        band.inputs.clear();
        for &c in &planned.cells {
            let (b, cut) = self.boundary_of(c as usize, planned.phi_ref, &mut band.inputs);
            band.b.push(b);
            band.touches_cut.push(cut);
        }
    }

    fn boundary_of(&self, i: usize, phi_ref: f64, inputs: &mut Vec<u32>) -> (f64, bool) {
        let mut b = 0.0;
        let mut cut = false;
        self.dims.for_each_neighbour(i, |_, j| {
            if self.local[j] != u32::MAX {
                return;
            }
            if self.status[j] == KNOWN {
                inputs.push(j as u32);
                let scaled = phi_ref - self.phi[j];
                if scaled > -708.0 {
                    b += scaled.exp();
                }
            } else if self.status[j] == UNKNOWN {
                cut = true;
            }
        });
        (b, cut)
    }

    /// Accepts what a replayed band accepted before (`accepted`, in the order of `cells` and
    /// `band.x`), if the cut still lies as far below the accepted values as the march requires
    /// of a new band; marks the cells whose value changed.
    fn take_band(
        &mut self,
        phi_ref: f64,
        cells: &[u32],
        accepted: &[bool],
        band: &Band,
        old_phi: &[f64],
        dirty: &mut Dirty,
    ) -> bool {
        let lowest = (0..cells.len())
            .filter(|&k| accepted[k])
            .fold(f64::INFINITY, |m: f64, k| m.min(band.x[k]));
        if !(lowest > 1e-250 && band.felt() <= DEEP_CUT / DEEP_ACCEPT * lowest) {
            return false;
        }
        for (k, &c) in cells.iter().enumerate() {
            if accepted[k] {
                let phi = phi_ref - band.x[k].ln();
                let c = c as usize;
                if phi != old_phi[c] {
                    dirty.mark(c);
                }
                self.know(c, phi);
            }
        }
        true
    }

    /// A planned band one of whose cells (and nothing else of it) has become an obstacle,
    /// solved around that cell with its stored factor (see [`PlannedBand::solve`]). `None`
    /// where that does not do: more than one changed cell, a cell deleted before, or an
    /// answer that would lose digits or does not hold its cut.
    fn deleted(
        &mut self,
        planned: &PlannedBand,
        band: &mut Band,
        old_phi: &[f64],
        dirty: &mut Dirty,
    ) -> Option<Arc<PlannedBand>> {
        if planned.deleted.is_some() {
            return None;
        }
        let mut changed = planned
            .cells
            .iter()
            .enumerate()
            .filter(|&(_, &c)| self.status[c as usize] != UNKNOWN);
        let (d, _) = changed.next()?;
        if changed.next().is_some() {
            return None;
        }
        let m = planned.cells.len();
        let mut unit = vec![0.0; m];
        unit[d] = 1.0;
        let mut z = vec![0.0; m];
        planned.factor.substitute(&mut unit, &mut z);
        let mut accepted = planned.accepted.clone();
        accepted[d] = false;
        let mut trial = PlannedBand::new(
            planned.phi_ref,
            planned.cells.clone(),
            accepted,
            planned.inputs.clone(),
            Arc::clone(&planned.factor),
            Some(Deleted { local: d as u32, z }),
        );
        for (k, &c) in planned.cells.iter().enumerate() {
            self.local[c as usize] = k as u32;
        }
        self.boundary(&trial, band);
        band.x.resize(m, 0.0);
        let solved = trial.solve(&mut band.b, &mut band.x);
        let taken = solved
            && self.take_band(
                trial.phi_ref,
                &trial.cells,
                &trial.accepted,
                band,
                old_phi,
                dirty,
            );
        for &c in &planned.cells {
            self.local[c as usize] = u32::MAX;
        }
        if !taken {
            return None;
        }
        trial.inputs = distinct(&band.inputs);
        Some(Arc::new(trial))
    }

    /// A planned band whose own cells changed, eliminated again without them.
    fn rebuilt(
        &mut self,
        planned: &PlannedBand,
        band: &mut Band,
        degree: f64,
        old_phi: &[f64],
        dirty: &mut Dirty,
    ) -> Option<Arc<PlannedBand>> {
        for &c in &planned.cells {
            self.local[c as usize] = u32::MAX;
        }
        let (cells, accepted): (Vec<u32>, Vec<bool>) = planned
            .cells
            .iter()
            .zip(&planned.accepted)
            .filter(|&(&c, _)| self.status[c as usize] == UNKNOWN)
            .map(|(&c, &a)| (c, a))
            .unzip();
        for (k, &c) in cells.iter().enumerate() {
            self.local[c as usize] = k as u32;
        }
        let mut ptr = Vec::with_capacity(cells.len() + 1);
        let mut col = Vec::new();
        ptr.push(0u32);
        band.b.clear();
        band.touches_cut.clear();
        band.inputs.clear();
        for &c in &cells {
            self.dims.for_each_neighbour(c as usize, |_, j| {
                if self.local[j] != u32::MAX {
                    col.push(self.local[j]);
                }
            });
            ptr.push(col.len() as u32);
            let (b, cut) = self.boundary_of(c as usize, planned.phi_ref, &mut band.inputs);
            band.b.push(b);
            band.touches_cut.push(cut);
        }
        band.x.clear();
        band.x.resize(cells.len(), 0.0);
        let solved = self
            .eliminator
            .solve(&ptr, &col, degree, &band.b, &mut band.x, None)
            .is_ok();
        self.stats.bands += 1;
        self.stats.eliminated_bands += 1;
        self.stats.work += cells.len() as f64;
        let phi_ref = planned.phi_ref;
        let taken = solved && self.take_band(phi_ref, &cells, &accepted, band, old_phi, dirty);
        for &c in &cells {
            self.local[c as usize] = u32::MAX;
        }
        taken.then(|| {
            let mut factor = self.eliminator.take_factor();
            factor.shrink_to_fit();
            Arc::new(PlannedBand::new(
                planned.phi_ref,
                cells,
                accepted,
                distinct(&band.inputs),
                Arc::new(factor),
                None,
            ))
        })
    }
}
