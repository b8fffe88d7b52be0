//! One elimination in minimum-degree order: a whole band, or one side of a split band.

use std::ops::Range;

use super::factor::Factor;
use super::{CAP, MAX_PIVOT_DEGREE, Slots, TooDense};

/// The state of one elimination: a whole band, or one side of a split band (indexed by the
/// band's node numbers; a side touches only its own nodes and the separator's).
#[derive(Debug, Default)]
pub(super) struct Part {
    pub(super) len: Vec<u8>,
    pub(super) slots: Vec<Slots>,
    pub(super) excess: Vec<f64>,
    pub(super) b: Vec<f64>,
    pub(super) done: Vec<bool>,
    /// Nodes by degree (stale entries skipped when popped), and the lowest bucket that may be
    /// non-empty.
    pub(super) buckets: Vec<Vec<u32>>,
    pub(super) lowest: usize,
    pub(super) factor: Factor,
    /// The right-hand side as each node was eliminated.
    pub(super) rhs: Vec<f64>,
}

impl Part {
    /// Empties the buffers for a band of `m` nodes.
    pub(super) fn reset(&mut self, m: usize) {
        self.len.clear();
        self.len.resize(m, 0);
        if self.slots.len() < m {
            self.slots.resize(m, Slots::default());
        }
        self.excess.clear();
        self.excess.resize(m, 0.0);
        self.b.clear();
        self.b.resize(m, 0.0);
        self.done.clear();
        self.done.resize(m, false);
        self.buckets.resize_with(CAP + 1, Vec::new);
        for bucket in &mut self.buckets {
            bucket.clear();
        }
        self.lowest = 0;
        self.factor.clear();
        self.rhs.clear();
        // Three to a little over four couplings a pivot on the maps of the benchmarks (2D and
        // 3D mazes): made once, never grown by copying.
        self.factor.reserve(m, 5 * m);
        self.rhs.reserve(m);
    }

    /// Node `k` with the neighbours `row` (weights 1), its excess and right-hand side; a node
    /// to eliminate (`pivot`) goes in its degree's bucket, any other is held back.
    pub(super) fn load(
        &mut self,
        k: usize,
        row: impl Iterator<Item = u32>,
        excess: f64,
        b: f64,
        pivot: bool,
    ) {
        let slots = &mut self.slots[k];
        let mut n = 0;
        for c in row {
            slots.nbr[n] = c;
            slots.w[n] = 1.0;
            n += 1;
        }
        self.len[k] = n as u8;
        self.excess[k] = excess;
        self.b[k] = b;
        if pivot {
            self.buckets[n].push(k as u32);
        } else {
            // Held back (a separator's node): never popped, never bucketed, until released.
            self.done[k] = true;
        }
    }

    /// Nodes `nodes` of the band `(ptr, col, b)` with every coupling they have, to eliminate.
    pub(super) fn load_pivots(
        &mut self,
        ptr: &[u32],
        col: &[u32],
        b: &[f64],
        degree: f64,
        nodes: Range<usize>,
    ) {
        for k in nodes {
            let row = &col[ptr[k] as usize..ptr[k + 1] as usize];
            let excess = degree - row.len() as f64;
            self.load(k, row.iter().copied(), excess, b[k], true);
        }
    }

    /// Eliminates the nodes in the buckets, lowest degree first. Returns the fill.
    pub(super) fn run(&mut self) -> Result<usize, TooDense> {
        let mut fill = 0usize;
        while let Some(k) = self.pop_lowest() {
            if usize::from(self.len[k]) > MAX_PIVOT_DEGREE {
                return Err(TooDense);
            }
            fill += self.eliminate(k)?;
        }
        Ok(fill)
    }

    /// The node of lowest degree not yet eliminated (the last pushed among equals).
    fn pop_lowest(&mut self) -> Option<usize> {
        while self.lowest <= CAP {
            while let Some(k) = self.buckets[self.lowest].pop() {
                let k = k as usize;
                if !self.done[k] && usize::from(self.len[k]) == self.lowest {
                    return Some(k);
                }
            }
            self.lowest += 1;
        }
        None
    }

    /// Eliminates node `k`: its row goes to the factor, its couplings, excess and right-hand
    /// side to its neighbours. Returns the couplings created.
    fn eliminate(&mut self, k: usize) -> Result<usize, TooDense> {
        self.done[k] = true;
        let n = usize::from(self.len[k]);
        let sk = self.excess[k];
        let bk = self.b[k];
        let pivot = &self.slots[k];
        let dk = sk + pivot.w[..n].iter().sum::<f64>();
        let factor = &mut self.factor;
        factor.order.push(k as u32);
        factor.pivot.push(dk);
        self.rhs.push(bk);
        // Element by element: the rows are too short for a call to memcpy to pay.
        for t in 0..n {
            factor.fcol.push(pivot.nbr[t]);
            factor.fval.push(pivot.w[t]);
        }
        factor.fptr.push(factor.fcol.len() as u32);
        let mut fill = 0;
        for t in 0..n {
            let i = self.slots[k].nbr[t] as usize;
            // A node is never its own neighbour.
            let [pivot, row] = self
                .slots
                .get_disjoint_mut([k, i])
                .expect("a neighbour is another node");
            let f = pivot.w[t] / dk;
            self.excess[i] += f * sk;
            self.b[i] += f * bk;
            let mut li = usize::from(self.len[i]);
            // k leaves i's list (swap with the last).
            if let Some(p) = row.nbr[..li].iter().position(|&c| c as usize == k) {
                li -= 1;
                row.nbr[p] = row.nbr[li];
                row.w[p] = row.w[li];
            }
            for u in 0..n {
                if u == t {
                    continue;
                }
                let j = pivot.nbr[u];
                fill += add_coupling(row, &mut li, j, f * pivot.w[u])?;
            }
            self.len[i] = li as u8;
            if !self.done[i] {
                self.buckets[li].push(i as u32);
                self.lowest = self.lowest.min(li);
            }
        }
        Ok(fill)
    }
}

/// Adds `w` to the coupling with `j` in `row` (of `len` entries), making it if it is new.
/// Returns the couplings created.
pub(super) fn add_coupling(
    row: &mut Slots,
    len: &mut usize,
    j: u32,
    w: f64,
) -> Result<usize, TooDense> {
    match row.nbr[..*len].iter().position(|&c| c == j) {
        Some(p) => {
            row.w[p] += w;
            Ok(0)
        }
        None => {
            if *len == CAP {
                return Err(TooDense);
            }
            row.nbr[*len] = j;
            row.w[*len] = w;
            *len += 1;
            Ok(1)
        }
    }
}
