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
//!
//! Two cores: a band of at least [`MIN_SPLIT`] nodes with a small layer near its middle
//! ([`separator`]) is eliminated in two sides at once. The nodes before the layer are
//! eliminated here and those after it on a helper thread (started by the first such band,
//! ended with the eliminator), each side adding into the layer's rows in its own buffers (the
//! layer's nodes held back); then the second side's additions are summed into the first's and
//! the layer is eliminated. It is the same cancellation-free elimination in another order, and
//! its factor replays it exactly ([`Factor::substitute`]), so a band gives the same values
//! whether the sides ran at once or one after the other (as they do where there is one core, or
//! if the helper is gone). The solve's thread waits for the second side spinning for a moment
//! ([`SPIN`]) before it sleeps, and so does the helper for its next job: waking would cost
//! more than the wait. Between sides, while the solve's thread builds and takes bands, the
//! helper runs the solve's chores ([`Eliminator::chore`]: finishing the plan's entries).

use std::ops::Range;
use std::sync::mpsc;
use std::time::Duration;

mod factor;
mod part;
mod side;

pub(crate) use factor::Factor;
use factor::Split;
use part::{Part, add_coupling};
use side::{Helper, Job, Side};

/// Neighbour slots per node.
const CAP: usize = 16;
/// The largest pivot degree eliminated; beyond it a multigrid band is cheaper.
const MAX_PIVOT_DEGREE: usize = 12;
/// The smallest band split in two sides eliminated side by side (smaller ones are not worth
/// the hand-off to the other core).
const MIN_SPLIT: usize = 512;
/// The largest separator a band is split at: its nodes become a clique once both sides are
/// eliminated, so it must stay well within [`CAP`] and [`MAX_PIVOT_DEGREE`].
const MAX_SEPARATOR: usize = 8;

/// How long the solve's thread spins for the second side before it sleeps, and the helper for
/// its next job. By the time the first side is done the second is nearly so, and a thread
/// woken from sleep takes tens of microseconds to run again on a busy machine: on the 64³ maze
/// that was a tenth of the solve. While a solve goes on, the next side comes within a band's
/// time (about half a millisecond on that maze); after the last band the helper spins once for
/// this long, then sleeps.
const SPIN: Duration = Duration::from_millis(1);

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

/// Where a band may be split to be eliminated on two cores: `depth` is each node's distance
/// from the band's boundary, in order (nodes numbered in breadth-first order, so every layer of
/// equal depth is a run of consecutive nodes). A layer separates the nodes before it from those
/// after it (an edge joins nodes at most one layer apart); the layer of at most
/// [`MAX_SEPARATOR`] nodes that leaves the two sides most even, each between 35% and 65% of the
/// band, or failing that between 20% and 80% (a band where a maze branches may have no small
/// layer near its middle; one core then waits for the other, but both work). `None` for a band
/// too small to split or without such a layer.
pub(crate) fn separator(depth: &[u32]) -> Option<Range<usize>> {
    let m = depth.len();
    if m < MIN_SPLIT {
        return None;
    }
    layer_between(depth, m * 35 / 100, m * 65 / 100)
        .or_else(|| layer_between(depth, m * 20 / 100, m * 80 / 100))
}

/// The layer of at most [`MAX_SEPARATOR`] nodes that leaves the two sides most even, with
/// every node before it from `lo` on and every node after it up to `hi`.
fn layer_between(depth: &[u32], lo: usize, hi: usize) -> Option<Range<usize>> {
    let m = depth.len();
    let mut best: Option<Range<usize>> = None;
    let mut start = 0;
    while start < m {
        let mut end = start + 1;
        while end < m && depth[end] == depth[start] {
            end += 1;
        }
        debug_assert!(end == m || depth[end] > depth[start], "depths in order");
        if start >= lo && end <= hi && end - start <= MAX_SEPARATOR {
            // The larger side is what the two cores wait for.
            let larger = |s: usize, e: usize| s.max(m - e);
            let better = best
                .as_ref()
                .is_none_or(|b| larger(start, end) < larger(b.start, b.end));
            if better {
                best = Some(start..end);
            }
        }
        if start > hi {
            break;
        }
        start = end;
    }
    best
}

/// Buffers of the elimination, kept from band to band.
#[derive(Debug, Default)]
pub(crate) struct Eliminator {
    main: Part,
    /// The second side's buffers while no band is split (boxed: they go to the other core and
    /// back in a message).
    side: Option<Box<Side>>,
    helper: HelperState,
}

/// The helper thread of an eliminator.
#[derive(Debug, Default)]
enum HelperState {
    /// Not needed yet: started by the first split band.
    #[default]
    Unstarted,
    Running(Helper),
    /// It could not be started (one core), or it stopped: split bands are then eliminated one
    /// side after the other here, with the same results.
    Alone,
}

impl Eliminator {
    /// Solves `(degree * I - A) x = b`, where `A` is the band's adjacency in compressed rows
    /// (`ptr`, `col`: every entry 1, symmetric) and `b >= 0`. Returns the fill (couplings
    /// created), or [`TooDense`] with `x` untouched.
    ///
    /// With a `separator` (see [`separator`]), the nodes before it and those after it are
    /// eliminated side by side, on two cores where there are two, then the separator's: the
    /// results are the same whether or not the two sides ran at once.
    pub(crate) fn solve(
        &mut self,
        ptr: &[u32],
        col: &[u32],
        degree: f64,
        b: &[f64],
        x: &mut [f64],
        separator: Option<Range<usize>>,
    ) -> Result<usize, TooDense> {
        let m = b.len();
        let Some(sep) = separator.filter(|s| !s.is_empty() && s.end < m && s.start > 0) else {
            self.main.reset(m);
            self.main.load_pivots(ptr, col, b, degree, 0..m);
            let fill = self.main.run()?;
            self.main.factor.back_substitute(&self.main.rhs, x);
            return Ok(fill);
        };
        // The second side goes to the other core while this one eliminates the first.
        let mut side = self.side.take().unwrap_or_default();
        side.prepare(ptr, col, b, degree, sep.clone());
        if matches!(self.helper, HelperState::Unstarted) {
            self.helper = Helper::start().map_or(HelperState::Alone, HelperState::Running);
        }
        let here = match &self.helper {
            HelperState::Running(helper) => match helper.jobs.send(Job::Side(side)) {
                Ok(()) => None,
                Err(mpsc::SendError(Job::Side(side))) => Some(side),
                Err(_) => unreachable!("a side was sent"),
            },
            _ => Some(side),
        };
        self.main.reset(m);
        self.main.load_pivots(ptr, col, b, degree, 0..sep.start);
        for k in sep.clone() {
            // The separator's couplings to the second side are that side's.
            let row = &col[ptr[k] as usize..ptr[k + 1] as usize];
            let ours = row.iter().copied().filter(|&c| (c as usize) < sep.end);
            self.main
                .load(k, ours, degree - row.len() as f64, b[k], false);
        }
        let first = self.main.run();
        let mut side = match here {
            Some(mut side) => {
                side.run();
                side
            }
            None => match &self.helper {
                HelperState::Running(helper) if let Some(side) = helper.receive() => side,
                // The helper is gone (it panicked): this core does it all again.
                _ => {
                    self.helper = HelperState::Alone;
                    return self.solve(ptr, col, degree, b, x, Some(sep));
                }
            },
        };
        let second = side.outcome.take().expect("the side ran");
        let merged = match (first, second) {
            (Ok(a), Ok(b)) => self.merge(&side.part, sep).map(|c| a + b + c),
            _ => Err(TooDense),
        };
        self.side = Some(side);
        let fill = merged? + self.main.run()?;
        self.main.factor.back_substitute(&self.main.rhs, x);
        Ok(fill)
    }

    /// Takes the second side's contributions into the separator's rows, its pivots after the
    /// first side's, and buckets the separator's nodes to be eliminated last.
    fn merge(&mut self, other: &Part, sep: Range<usize>) -> Result<usize, TooDense> {
        let main = &mut self.main;
        let mut fill = 0;
        for s in sep.clone() {
            let mut li = usize::from(main.len[s]);
            let theirs = &other.slots[s];
            for t in 0..usize::from(other.len[s]) {
                debug_assert!(
                    sep.contains(&(theirs.nbr[t] as usize)),
                    "only the separator is left"
                );
                fill += add_coupling(&mut main.slots[s], &mut li, theirs.nbr[t], theirs.w[t])?;
            }
            main.len[s] = li as u8;
            main.excess[s] += other.excess[s];
            main.b[s] += other.b[s];
        }
        let first = main.factor.order.len();
        main.factor.append(&other.factor);
        main.rhs.extend_from_slice(&other.rhs);
        main.factor.split = Some(Split {
            second: first..main.factor.order.len(),
            separator: sep.clone(),
        });
        main.lowest = 0;
        for s in sep {
            main.done[s] = false;
            main.buckets[usize::from(main.len[s])].push(s as u32);
        }
        Ok(fill)
    }

    /// Runs `chore` on the other core if its thread is there (after the jobs sent before it),
    /// else here and now. For work off this thread's path that sends its own results.
    pub(crate) fn chore(&mut self, chore: Box<dyn FnOnce() + Send>) {
        let chore = match &self.helper {
            HelperState::Running(helper) => match helper.jobs.send(Job::Chore(chore)) {
                Ok(()) => return,
                Err(mpsc::SendError(job)) => job,
            },
            _ => Job::Chore(chore),
        };
        if let Job::Chore(chore) = chore {
            chore();
        }
    }

    /// The factor of the last successful [`Eliminator::solve`] (the buffers are made again for
    /// the next band), with room to spare: see [`Factor::shrink_to_fit`].
    pub(crate) fn take_factor(&mut self) -> Factor {
        std::mem::take(&mut self.main.factor)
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
            .solve(&ptr, &col, 4.0, &b, &mut x, None)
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
        e.solve(&ptr, &col, 4.0, &b, &mut x, None).unwrap();
        let factor = e.take_factor();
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

    /// A `w x h` grid graph in breadth-first order from its first column, with each node's
    /// depth (its column plus one) and `b = 1` on the first column.
    fn strip(w: usize, h: usize) -> (Vec<u32>, Vec<u32>, Vec<f64>, Vec<u32>) {
        // Node (x, y) is numbered x * h + y: columns are the layers.
        let id = |x: usize, y: usize| (x * h + y) as u32;
        let (mut ptr, mut col, mut b, mut depth) = (vec![0u32], Vec::new(), Vec::new(), Vec::new());
        for x in 0..w {
            for y in 0..h {
                if x > 0 {
                    col.push(id(x - 1, y));
                }
                if x + 1 < w {
                    col.push(id(x + 1, y));
                }
                if y > 0 {
                    col.push(id(x, y - 1));
                }
                if y + 1 < h {
                    col.push(id(x, y + 1));
                }
                ptr.push(col.len() as u32);
                b.push(if x == 0 { 1.0 } else { 0.0 });
                depth.push(x as u32 + 1);
            }
        }
        (ptr, col, b, depth)
    }

    #[test]
    fn a_band_split_in_two_sides_solves_as_a_whole_one_does() {
        let (w, h) = (300, 3);
        let (ptr, col, b, depth) = strip(w, h);
        let sep = separator(&depth).expect("a 900-node strip splits");
        assert_eq!(sep.len(), h, "one column separates");
        assert!(sep.start >= 900 * 35 / 100 && sep.end <= 900 * 65 / 100);
        let mut whole = vec![0.0; w * h];
        Eliminator::default()
            .solve(&ptr, &col, 4.0, &b, &mut whole, None)
            .unwrap();
        let mut split = vec![0.0; w * h];
        let mut e = Eliminator::default();
        e.solve(&ptr, &col, 4.0, &b, &mut split, Some(sep.clone()))
            .unwrap();
        // Another order of the same cancellation-free elimination: every value to a few
        // rounding errors relative, down to the smallest.
        for k in 0..w * h {
            assert!(
                (split[k] / whole[k] - 1.0).abs() < 1e-12,
                "node {k}: {} vs {}",
                split[k],
                whole[k]
            );
        }
        assert!(whole[w * h - 1] < 1e-90, "{}", whole[w * h - 1]);
        // The same on one core, bit for bit; and the factor solves it again bit for bit.
        let mut alone = Eliminator {
            helper: HelperState::Alone,
            ..Eliminator::default()
        };
        let mut one_core = vec![0.0; w * h];
        alone
            .solve(&ptr, &col, 4.0, &b, &mut one_core, Some(sep))
            .unwrap();
        assert_eq!(one_core, split);
        let factor = e.take_factor();
        let mut again = vec![0.0; w * h];
        factor.substitute(&mut b.clone(), &mut again);
        assert_eq!(again, split);
    }

    #[test]
    fn a_split_band_too_dense_on_one_side_is_given_up() {
        // A strip 40 wide: no layer is small enough to split at, and a dense second side
        // given as the split makes the whole band too dense, with x untouched.
        let (ptr, col, b, depth) = strip(40, 40);
        assert_eq!(separator(&depth), None);
        let mut x = vec![0.5; 1600];
        let got = Eliminator::default().solve(&ptr, &col, 4.0, &b, &mut x, Some(800..840));
        assert_eq!(got, Err(TooDense));
        assert!(x.iter().all(|&v| v == 0.5));
    }

    #[test]
    fn a_small_band_is_not_split() {
        let (_, _, _, depth) = strip(100, 3);
        assert_eq!(separator(&depth), None);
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
        let got = Eliminator::default().solve(&ptr, &col, 4.0, &b, &mut x, None);
        assert_eq!(got, Err(TooDense));
        assert!(x.iter().all(|&v| v == 0.5));
    }
}
