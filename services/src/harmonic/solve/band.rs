//! A band of the march: made from the frontier's seeds (its cells, rows and boundary), and what
//! it resolved taken from it (accepted cells, guesses for the rest, the new frontier).

use super::{Front, INPUT, KNOWN, March, UNKNOWN};
use crate::harmonic::multigrid::Csr;

/// A band and its scaled problem.
#[derive(Debug, Default)]
pub(super) struct Band {
    pub(super) cells: Vec<u32>,
    /// The known cells next to the band (each once): its Dirichlet values come from them.
    pub(super) inputs: Vec<u32>,
    pub(super) depth: Vec<u32>,
    pub(super) touches_cut: Vec<bool>,
    pub(super) matrix: Csr,
    pub(super) b: Vec<f64>,
    pub(super) x: Vec<f64>,
}

impl Band {
    /// The largest value next to the cut: how much the cut can have lowered the rest.
    pub(super) fn felt(&self) -> f64 {
        felt(&self.x, &self.touches_cut)
    }
}

/// The largest of `x` where `touches_cut`.
pub(super) fn felt(x: &[f64], touches_cut: &[bool]) -> f64 {
    x.iter()
        .zip(touches_cut)
        .filter(|&(_, &t)| t)
        .fold(0.0, |m: f64, (&x, _)| m.max(x))
}

impl March<'_> {
    /// Leaves a band unsolved, its values kept as the next band's start.
    pub(super) fn forget(&mut self, band: &Band, phi_ref: f64) {
        for (k, &i) in band.cells.iter().enumerate() {
            self.set_guess(i as usize, log_guess(phi_ref, band.x[k]));
            self.local[i as usize] = u32::MAX;
        }
    }

    /// The band: unknown cells within `depth_limit` steps of a seed, and its scaled Dirichlet
    /// problem (known neighbours at `exp(phi_ref - phi)`, the cut and obstacles at 0).
    ///
    /// With `guesses`, the band's values start from the guesses (for multigrid); else at 0.
    pub(super) fn build_band(
        &mut self,
        seeds: &[u32],
        phi_ref: f64,
        depth_limit: usize,
        guesses: bool,
        band: &mut Band,
    ) {
        band.cells.clear();
        band.depth.clear();
        for &c in seeds {
            self.dims.for_each_neighbour(c as usize, |_, j| {
                if self.status[j] == UNKNOWN && self.local[j] == u32::MAX {
                    self.local[j] = band.cells.len() as u32;
                    band.cells.push(j as u32);
                    band.depth.push(1);
                }
            });
        }
        // Breadth first, each cell's row made as it is reached: its neighbours in the band
        // (the unknown ones not yet in it join it, unless the cell is as deep as the band
        // goes), and its boundary. A loop over the neighbours, not a closure: this is the
        // solve's hottest loop outside the elimination, and the closure was called, not
        // inlined (10% of a 64³ maze's solve).
        let degree = (2 * self.dims.rank()) as f64;
        let old = std::mem::take(&mut band.matrix);
        let (mut ptr, mut col) = (old.ptr, old.col);
        ptr.clear();
        col.clear();
        ptr.push(0);
        band.b.clear();
        band.touches_cut.clear();
        band.x.clear();
        band.inputs.clear();
        let mut head = 0;
        let mut nbrs = [0usize; 6];
        while head < band.cells.len() {
            let i = band.cells[head] as usize;
            let d = band.depth[head];
            head += 1;
            let deeper = (d as usize) < depth_limit;
            let mut b = 0.0;
            let mut cut = false;
            let count = self.dims.neighbours(i, &mut nbrs);
            for &j in &nbrs[..count] {
                match self.status[j] {
                    UNKNOWN => {
                        let mut l = self.local[j];
                        if l == u32::MAX {
                            if !deeper {
                                cut = true;
                                continue;
                            }
                            l = band.cells.len() as u32;
                            self.local[j] = l;
                            band.cells.push(j as u32);
                            band.depth.push(d + 1);
                        }
                        col.push(l);
                    }
                    KNOWN => {
                        if self.local[j] == u32::MAX {
                            self.local[j] = INPUT;
                            band.inputs.push(j as u32);
                        }
                        let scaled = phi_ref - self.phi[j];
                        // Below this the term is not a normal f64: nothing the band accepts.
                        if scaled > -708.0 {
                            b += scaled.exp();
                        }
                    }
                    _ => {}
                }
            }
            ptr.push(col.len() as u32);
            band.b.push(b);
            band.touches_cut.push(cut);
            band.x.push(if guesses {
                f64::min(1.0, (phi_ref - self.guess_of(i)).exp())
            } else {
                0.0
            });
        }
        for &j in &band.inputs {
            self.local[j as usize] = u32::MAX;
        }
        let m = band.cells.len();
        let a = Csr {
            ptr,
            col,
            val: Vec::new(),
            diag: vec![degree; m],
            unit: true,
        };
        band.matrix = a;
    }

    /// Accepts what the band resolved (values at or above `accept`), keeps the rest as a start
    /// for the next band, and moves the frontier. Returns the deepest band depth whose values
    /// are above `cut`.
    pub(super) fn accept(
        &mut self,
        band: &Band,
        phi_ref: f64,
        seeds: &[u32],
        accept: f64,
        cut: f64,
    ) -> usize {
        let accepted = |x: f64| x >= accept;
        // An accepted band cell has unknown space next to it where the band was cut or a
        // neighbour in the band was not accepted: an eliminated band's rows say which without a
        // look at the grid, in the same pass. A multigrid band's rows went to its solver: a
        // second pass looks at the grid once every state is set (and checks the rows in debug
        // builds).
        let rows = &band.matrix;
        let has_rows = rows.ptr.len() == band.cells.len() + 1;
        let open_by_rows = |k: usize| {
            let row = &rows.col[rows.ptr[k] as usize..rows.ptr[k + 1] as usize];
            band.touches_cut[k] || row.iter().any(|&c| !accepted(band.x[c as usize]))
        };
        let mut deepest_felt = 0u32;
        for (k, &i) in band.cells.iter().enumerate() {
            let i = i as usize;
            let x = band.x[k];
            self.local[i] = u32::MAX;
            if accepted(x) {
                self.status[i] = KNOWN;
                self.phi[i] = phi_ref - x.ln();
                self.unknown -= 1;
                if has_rows && open_by_rows(k) {
                    self.heap.push(Front {
                        phi: self.phi[i],
                        cell: i as u32,
                    });
                }
            } else {
                self.set_guess(i, log_guess(phi_ref, x));
            }
            if x > cut {
                deepest_felt = deepest_felt.max(band.depth[k]);
            }
        }
        if !has_rows || cfg!(debug_assertions) {
            for (k, &i) in band.cells.iter().enumerate() {
                let i = i as usize;
                if self.status[i] != KNOWN {
                    continue;
                }
                let open = self.has_unknown_neighbour(i);
                if has_rows {
                    debug_assert_eq!(open_by_rows(k), open, "cell {i}");
                } else if open {
                    self.heap.push(Front {
                        phi: self.phi[i],
                        cell: i as u32,
                    });
                }
            }
        }
        for &i in seeds {
            let i = i as usize;
            if self.status[i] == KNOWN && self.has_unknown_neighbour(i) {
                self.heap.push(Front {
                    phi: self.phi[i],
                    cell: i as u32,
                });
            }
        }
        deepest_felt as usize
    }
}

/// The potential a band value stands for, as a guess: `+inf` (no guess) where rounding left the
/// value at 0 or below.
fn log_guess(phi_ref: f64, x: f64) -> f64 {
    if x > 0.0 {
        phi_ref - x.ln()
    } else {
        f64::INFINITY
    }
}
