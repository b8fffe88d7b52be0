//! Sparse elimination of a band's scaled Dirichlet problem in the form that keeps every
//! value's relative accuracy, for bands whose graph stays thin (corridors, mazes).
//!
//! The band's matrix is `degree * I - adjacency` over its cells: a symmetric M-matrix. It is
//! eliminated in minimum-degree order in the Grassmann–Taksar–Heyman form: each node keeps its
//! *excess* (its diagonal minus its off-diagonal weights: the coupling to the band's Dirichlet
//! boundary), eliminating a node adds non-negative amounts to its neighbours' excesses,
//! couplings and right-hand sides, and every pivot is recomputed as excess plus couplings. No
//! operation subtracts, so nothing cancels: each unknown comes out with a relative error of a
//! few rounding errors per elimination step it depends on, however small it is. That is what
//! lets a band reach down to values of `1e-100` and below, where the multigrid bands, accurate to
//! an absolute tolerance, must stop at `1e-12`.
//!
//! Minimum degree keeps the fill bounded on graphs of small width: along a corridor the
//! eliminated part leaves a clique of about its cross-section. In open space the degrees grow;
//! once the lowest degree left passes [`MAX_PIVOT_DEGREE`], or a node would have more than
//! [`CAP`] neighbours, the elimination gives up ([`TooDense`]) and the caller takes a multigrid
//! band instead.

/// Neighbour slots per node.
const CAP: usize = 16;
/// The largest pivot degree eliminated; beyond it a multigrid band is cheaper.
const MAX_PIVOT_DEGREE: usize = 12;

/// The band's graph grew too dense for elimination to pay.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct TooDense;

/// A node's neighbours and coupling weights (the first `len` of each), side by side in
/// memory.
#[derive(Clone, Copy, Debug)]
struct Slots {
    nbr: [u32; CAP],
    w: [f64; CAP],
}

impl Default for Slots {
    fn default() -> Self {
        Self {
            nbr: [0; CAP],
            w: [0.0; CAP],
        }
    }
}

/// Buffers of the elimination, kept from band to band.
#[derive(Debug, Default)]
pub(crate) struct Eliminator {
    len: Vec<u8>,
    slots: Vec<Slots>,
    excess: Vec<f64>,
    b: Vec<f64>,
    done: Vec<bool>,
    /// Nodes by degree (stale entries skipped when popped), and the lowest bucket that may be
    /// non-empty.
    buckets: Vec<Vec<u32>>,
    lowest: usize,
    factor: Factor,
    /// The right-hand side as each node was eliminated.
    rhs: Vec<f64>,
}

/// An elimination's result, enough to solve the same band again for another right-hand side
/// (a replan whose change lies elsewhere): the pivots in elimination order, and each pivot's
/// couplings to the nodes eliminated after it.
#[derive(Debug, Default, Clone)]
pub(crate) struct Factor {
    order: Vec<u32>,
    pivot: Vec<f64>,
    fptr: Vec<u32>,
    fcol: Vec<u32>,
    fval: Vec<f64>,
}

impl Factor {
    /// Solves the factored system for `b` (overwritten), into `x`: the same operations, in
    /// the same order, as the elimination did, so the same `b` gives the same `x` bit for bit.
    pub(crate) fn substitute(&self, b: &mut [f64], x: &mut [f64]) {
        let mut rhs = Vec::with_capacity(self.order.len());
        for (idx, &k) in self.order.iter().enumerate() {
            let bk = b[k as usize];
            rhs.push(bk);
            let dk = self.pivot[idx];
            for e in self.fptr[idx] as usize..self.fptr[idx + 1] as usize {
                b[self.fcol[e] as usize] += self.fval[e] / dk * bk;
            }
        }
        self.back_substitute(&rhs, x);
    }

    fn back_substitute(&self, rhs: &[f64], x: &mut [f64]) {
        for idx in (0..self.order.len()).rev() {
            let mut s = rhs[idx];
            for e in self.fptr[idx] as usize..self.fptr[idx + 1] as usize {
                s += self.fval[e] * x[self.fcol[e] as usize];
            }
            x[self.order[idx] as usize] = s / self.pivot[idx];
        }
    }

    fn reserve(&mut self, pivots: usize, entries: usize) {
        self.order.reserve(pivots);
        self.pivot.reserve(pivots);
        self.fptr.reserve(pivots + 1);
        self.fcol.reserve(entries);
        self.fval.reserve(entries);
    }

    fn clear(&mut self) {
        self.order.clear();
        self.pivot.clear();
        self.fptr.clear();
        self.fptr.push(0);
        self.fcol.clear();
        self.fval.clear();
    }

    /// Bytes held.
    pub(crate) fn bytes(&self) -> usize {
        4 * (self.order.len() + self.fptr.len() + self.fcol.len())
            + 8 * (self.pivot.len() + self.fval.len())
    }
}

impl Eliminator {
    /// Solves `(degree * I - A) x = b`, where `A` is the band's adjacency in compressed rows
    /// (`ptr`, `col`: every entry 1, symmetric) and `b >= 0`. Returns the fill (couplings
    /// created), or [`TooDense`] with `x` untouched.
    pub(crate) fn solve(
        &mut self,
        ptr: &[u32],
        col: &[u32],
        degree: f64,
        b: &[f64],
        x: &mut [f64],
    ) -> Result<usize, TooDense> {
        let m = b.len();
        self.len.clear();
        self.len.resize(m, 0);
        if self.slots.len() < m {
            self.slots.resize(m, Slots::default());
        }
        self.excess.clear();
        self.done.clear();
        self.done.resize(m, false);
        self.b.clear();
        self.b.extend_from_slice(b);
        self.buckets.resize_with(CAP + 1, Vec::new);
        for bucket in &mut self.buckets {
            bucket.clear();
        }
        self.lowest = 0;
        self.factor.clear();
        self.rhs.clear();
        // About four couplings a pivot on the maps of the benchmarks: grown once, not doubled.
        self.factor.reserve(m, 4 * m);
        self.rhs.reserve(m);
        for k in 0..m {
            let row = &col[ptr[k] as usize..ptr[k + 1] as usize];
            let slots = &mut self.slots[k];
            for (t, &c) in row.iter().enumerate() {
                slots.nbr[t] = c;
                slots.w[t] = 1.0;
            }
            self.len[k] = row.len() as u8;
            self.excess.push(degree - row.len() as f64);
            self.buckets[row.len()].push(k as u32);
        }
        let mut fill = 0usize;
        while let Some(k) = self.pop_lowest() {
            if usize::from(self.len[k]) > MAX_PIVOT_DEGREE {
                return Err(TooDense);
            }
            fill += self.eliminate(k)?;
        }
        self.factor.back_substitute(&self.rhs, x);
        Ok(fill)
    }

    /// A copy of the factor of the last successful [`Eliminator::solve`], exactly sized (the
    /// buffers stay here, grown, for the next band).
    pub(crate) fn factor(&self) -> Factor {
        self.factor.clone()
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
        let pivot = self.slots[k];
        let sk = self.excess[k];
        let bk = self.b[k];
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
            let i = pivot.nbr[t] as usize;
            let f = pivot.w[t] / dk;
            self.excess[i] += f * sk;
            self.b[i] += f * bk;
            let row = &mut self.slots[i];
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
                let add = f * pivot.w[u];
                match row.nbr[..li].iter().position(|&c| c == j) {
                    Some(p) => row.w[p] += add,
                    None => {
                        if li == CAP {
                            return Err(TooDense);
                        }
                        row.nbr[li] = j;
                        row.w[li] = add;
                        li += 1;
                        fill += 1;
                    }
                }
            }
            self.len[i] = li as u8;
            self.buckets[li].push(i as u32);
            self.lowest = self.lowest.min(li);
        }
        Ok(fill)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A path of `n` nodes with `degree` 4 and `b = 1` at node 0: the one-wide corridor.
    fn path(n: usize) -> (Vec<u32>, Vec<u32>, Vec<f64>) {
        let mut ptr = vec![0u32];
        let mut col = Vec::new();
        for k in 0..n {
            if k > 0 {
                col.push(k as u32 - 1);
            }
            if k + 1 < n {
                col.push(k as u32 + 1);
            }
            ptr.push(col.len() as u32);
        }
        let mut b = vec![0.0; n];
        b[0] = 1.0;
        (ptr, col, b)
    }

    #[test]
    fn a_corridor_keeps_relative_accuracy_down_to_tiny_values() {
        let n = 400;
        let (ptr, col, b) = path(n);
        let mut x = vec![0.0; n];
        Eliminator::default()
            .solve(&ptr, &col, 4.0, &b, &mut x)
            .unwrap();
        // The exact ratios, by the backward recursion r_k = 1 / (4 - r_{k+1}) with r_n = 0.
        let mut r = vec![0.0f64; n + 1];
        for k in (0..n).rev() {
            r[k] = 1.0 / (4.0 - r[k + 1]);
        }
        let mut v = 1.0;
        for k in 0..n {
            v *= r[k];
            assert!((x[k] / v - 1.0).abs() < 1e-12, "node {k}: {} vs {v}", x[k]);
        }
        assert!(x[n - 1] < 1e-220);
    }

    #[test]
    fn a_factor_solves_again_bit_for_bit() {
        let (ptr, col, b) = path(50);
        let mut x = vec![0.0; 50];
        let mut e = Eliminator::default();
        e.solve(&ptr, &col, 4.0, &b, &mut x).unwrap();
        let factor = e.factor();
        let mut again = vec![0.0; 50];
        factor.substitute(&mut b.clone(), &mut again);
        assert_eq!(again, x);
        // Another right-hand side: the far end held at 1 as well, so the values are symmetric.
        let mut b2 = b.clone();
        b2[49] = 1.0;
        factor.substitute(&mut b2, &mut again);
        for k in 0..50 {
            assert!((again[k] / again[49 - k] - 1.0).abs() < 1e-13);
        }
        assert!(factor.bytes() > 0);
    }

    #[test]
    fn a_dense_graph_is_given_up() {
        // A 40 x 40 open grid: minimum degree passes the limit.
        let side = 40;
        let mut ptr = vec![0u32];
        let mut col = Vec::new();
        for y in 0..side {
            for x in 0..side {
                let k = y * side + x;
                if x > 0 {
                    col.push(k as u32 - 1);
                }
                if x + 1 < side {
                    col.push(k as u32 + 1);
                }
                if y > 0 {
                    col.push((k - side) as u32);
                }
                if y + 1 < side {
                    col.push((k + side) as u32);
                }
                ptr.push(col.len() as u32);
            }
        }
        let b = vec![1.0; side * side];
        let mut x = vec![0.5; side * side];
        let got = Eliminator::default().solve(&ptr, &col, 4.0, &b, &mut x);
        assert_eq!(got, Err(TooDense));
        assert!(x.iter().all(|&v| v == 0.5));
    }
}
