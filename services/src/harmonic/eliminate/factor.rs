//! A band's stored factor, and its replay for another right-hand side.

use std::ops::Range;

/// An elimination's result, enough to solve the same band again for another right-hand side
/// (a replan whose change lies elsewhere): the pivots in elimination order, and each pivot's
/// couplings to the nodes eliminated after it.
#[derive(Debug, Default, Clone)]
pub(crate) struct Factor {
    pub(super) order: Vec<u32>,
    pub(super) pivot: Vec<f64>,
    pub(super) fptr: Vec<u32>,
    pub(super) fcol: Vec<u32>,
    pub(super) fval: Vec<f64>,
    /// For a band eliminated in two sides: see [`Split`].
    pub(super) split: Option<Split>,
}

/// How a split band was eliminated: the first side's pivots, then the second side's (`second`,
/// by pivot index), which added into the separator's right-hand sides (`separator`, by node)
/// in an accumulator of their own that was added to the first side's at the end; then the
/// separator's pivots.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct Split {
    pub(super) second: Range<usize>,
    pub(super) separator: Range<usize>,
}

impl Factor {
    /// Solves the factored system for `b` (overwritten), into `x`: the same operations, in
    /// the same order, as the elimination did, so the same `b` gives the same `x` bit for bit.
    pub(crate) fn substitute(&self, b: &mut [f64], x: &mut [f64]) {
        let mut rhs = Vec::with_capacity(self.order.len());
        let (second, separator) = match &self.split {
            Some(s) => (s.second.clone(), s.separator.clone()),
            None => (0..0, 0..0),
        };
        let mut side = vec![0.0; separator.len()];
        for (idx, &k) in self.order.iter().enumerate() {
            if idx == second.end && !separator.is_empty() {
                for (s, &add) in separator.clone().zip(&side) {
                    b[s] += add;
                }
            }
            let bk = b[k as usize];
            rhs.push(bk);
            let dk = self.pivot[idx];
            let into_side = second.contains(&idx);
            for e in self.fptr[idx] as usize..self.fptr[idx + 1] as usize {
                let c = self.fcol[e] as usize;
                let add = self.fval[e] / dk * bk;
                if into_side && separator.contains(&c) {
                    side[c - separator.start] += add;
                } else {
                    b[c] += add;
                }
            }
        }
        self.back_substitute(&rhs, x);
    }

    pub(super) fn back_substitute(&self, rhs: &[f64], x: &mut [f64]) {
        for idx in (0..self.order.len()).rev() {
            let mut s = rhs[idx];
            for e in self.fptr[idx] as usize..self.fptr[idx + 1] as usize {
                s += self.fval[e] * x[self.fcol[e] as usize];
            }
            x[self.order[idx] as usize] = s / self.pivot[idx];
        }
    }

    pub(super) fn reserve(&mut self, pivots: usize, entries: usize) {
        self.order.reserve(pivots);
        self.pivot.reserve(pivots);
        self.fptr.reserve(pivots + 1);
        self.fcol.reserve(entries);
        self.fval.reserve(entries);
    }

    pub(super) fn clear(&mut self) {
        self.order.clear();
        self.pivot.clear();
        self.fptr.clear();
        self.fptr.push(0);
        self.fcol.clear();
        self.fval.clear();
        self.split = None;
    }

    /// Appends `other`'s pivots after this factor's.
    pub(super) fn append(&mut self, other: &Factor) {
        let base = *self.fptr.last().expect("fptr starts at 0");
        self.order.extend_from_slice(&other.order);
        self.pivot.extend_from_slice(&other.pivot);
        self.fptr.extend(other.fptr[1..].iter().map(|&p| base + p));
        self.fcol.extend_from_slice(&other.fcol);
        self.fval.extend_from_slice(&other.fval);
    }

    /// Gives back the room the elimination's buffers had spare (a factor kept for replanning
    /// holds only what it needs).
    pub(crate) fn shrink_to_fit(&mut self) {
        self.order.shrink_to_fit();
        self.pivot.shrink_to_fit();
        self.fptr.shrink_to_fit();
        self.fcol.shrink_to_fit();
        self.fval.shrink_to_fit();
    }

    /// Bytes held.
    pub(crate) fn bytes(&self) -> usize {
        4 * (self.order.len() + self.fptr.len() + self.fcol.len())
            + 8 * (self.pivot.len() + self.fval.len())
    }
}
