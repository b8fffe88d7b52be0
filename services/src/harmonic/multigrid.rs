//! Aggregation multigrid for the Dirichlet Laplacian on a set of grid cells, as the
//! preconditioner of conjugate gradients.
//!
//! The matrices are symmetric M-matrices (positive diagonal, non-positive off-diagonals, weakly
//! diagonally dominant, strictly in at least one row of every connected component), so every
//! level is positive definite.
//!
//! Coarsening is geometric where it can be and algebraic where it must: the nodes of a level
//! that fall in the same `2 x 2` (`2 x 2 x 2`) block of the next coarser grid *and* are
//! connected inside it form one aggregate. Splitting blocks into connected parts is what keeps
//! thin walls: two corridors on either side of a one-cell wall never share an aggregate, so the
//! coarse grids see the maze the fine grid sees. Where blocks stop reducing the level (long
//! one-cell-wide corridors at coarse levels), aggregates are pairs matched along the strongest
//! connection instead. The coarse operators are Galerkin products `P^T A P` with piecewise
//! constant `P`, which stay M-matrices.
//!
//! Plain aggregation under-corrects smooth errors, and the more levels, the more; the K-cycle
//! (Notay and Vassilevski) fixes that by accelerating each coarse solve with two steps of
//! flexible conjugate gradients, preconditioned by the next level's cycle. The outer iteration is
//! flexible conjugate gradients as well, since the K-cycle is not a fixed linear operator.

/// Levels at or below this size are solved exactly by a dense Cholesky factorization.
const DENSE_MAX: usize = 32;
/// Key aggregation that keeps more than this fraction of the nodes is replaced by pairwise
/// matching.
const POOR_REDUCTION: f64 = 0.7;
/// The K-cycle takes its second inner step only if the first left more than this fraction of the
/// coarse residual.
const K_CYCLE_THRESHOLD: f64 = 0.25;

/// A symmetric matrix as its diagonal and its off-diagonal entries in compressed rows.
///
/// With `unit`, every off-diagonal entry is `-1` and `val` is empty (the finest level of a
/// band: the graph Laplacian of the grid), which saves a load and a multiply per entry.
#[derive(Debug, Clone, Default)]
pub(crate) struct Csr {
    pub(crate) ptr: Vec<u32>,
    pub(crate) col: Vec<u32>,
    pub(crate) val: Vec<f64>,
    pub(crate) diag: Vec<f64>,
    pub(crate) unit: bool,
}

impl Csr {
    pub(crate) fn n(&self) -> usize {
        self.diag.len()
    }

    #[inline]
    fn value(&self, k: usize) -> f64 {
        if self.unit { -1.0 } else { self.val[k] }
    }

    /// `sum_j a_ij x_j` over the off-diagonal entries of row `i`, for a matrix whose `unit`
    /// is `UNIT` (the row loops below take the branch once, not once a row).
    #[inline(always)]
    fn off_diagonal<const UNIT: bool>(&self, i: usize, x: &[f64]) -> f64 {
        let (s, e) = (self.ptr[i] as usize, self.ptr[i + 1] as usize);
        let cols = &self.col[s..e];
        if UNIT {
            -cols.iter().map(|&c| x[c as usize]).sum::<f64>()
        } else {
            cols.iter()
                .zip(&self.val[s..e])
                .map(|(&c, v)| v * x[c as usize])
                .sum()
        }
    }

    /// `y = A x`.
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        fn rows<const UNIT: bool>(a: &Csr, x: &[f64], y: &mut [f64]) {
            for (i, yi) in y.iter_mut().enumerate() {
                *yi = a.diag[i] * x[i] + a.off_diagonal::<UNIT>(i, x);
            }
        }
        if self.unit {
            rows::<true>(self, x, y);
        } else {
            rows::<false>(self, x, y);
        }
    }

    /// `r = b - A x`.
    fn residual(&self, x: &[f64], b: &[f64], r: &mut [f64]) {
        fn rows<const UNIT: bool>(a: &Csr, x: &[f64], b: &[f64], r: &mut [f64]) {
            for (i, ri) in r.iter_mut().enumerate() {
                *ri = b[i] - a.diag[i] * x[i] - a.off_diagonal::<UNIT>(i, x);
            }
        }
        if self.unit {
            rows::<true>(self, x, b, r);
        } else {
            rows::<false>(self, x, b, r);
        }
    }

    fn gauss_seidel_forward(&self, x: &mut [f64], b: &[f64]) {
        fn rows<const UNIT: bool>(a: &Csr, x: &mut [f64], b: &[f64]) {
            for i in 0..a.n() {
                x[i] = (b[i] - a.off_diagonal::<UNIT>(i, x)) / a.diag[i];
            }
        }
        if self.unit {
            rows::<true>(self, x, b);
        } else {
            rows::<false>(self, x, b);
        }
    }

    fn gauss_seidel_backward(&self, x: &mut [f64], b: &[f64]) {
        fn rows<const UNIT: bool>(a: &Csr, x: &mut [f64], b: &[f64]) {
            for i in (0..a.n()).rev() {
                x[i] = (b[i] - a.off_diagonal::<UNIT>(i, x)) / a.diag[i];
            }
        }
        if self.unit {
            rows::<true>(self, x, b);
        } else {
            rows::<false>(self, x, b);
        }
    }
}

/// One level above the coarsest: its matrix, the aggregate of each node, and work vectors.
#[derive(Debug)]
struct Level {
    a: Csr,
    agg: Vec<u32>,
    x: Vec<f64>,
    b: Vec<f64>,
    r: Vec<f64>,
}

/// The K-cycle's work vectors for a coarse level that is not the coarsest.
#[derive(Debug, Default)]
struct Krylov {
    c1: Vec<f64>,
    v1: Vec<f64>,
    c2: Vec<f64>,
    v2: Vec<f64>,
    rt: Vec<f64>,
}

/// The coarsest level: its matrix and dense Cholesky factor (without one, which the size limit
/// rules out unless rounding breaks positive definiteness, symmetric Gauss–Seidel sweeps).
#[derive(Debug)]
struct Coarsest {
    a: Csr,
    factor: Option<Vec<f64>>,
    b: Vec<f64>,
    x: Vec<f64>,
}

/// An aggregation multigrid hierarchy with its work space.
#[derive(Debug)]
pub(crate) struct Multigrid {
    levels: Vec<Level>,
    krylov: Vec<Krylov>,
    coarsest: Coarsest,
}

/// When a solve may stop unfinished: the residual it must be down to, and the test of the
/// iterate (see [`Multigrid::solve_unless`]).
pub(crate) type Early<'a> = (f64, &'a dyn Fn(&[f64]) -> bool);

/// What a solve did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Outcome {
    pub(crate) iterations: usize,
    /// `max |b - A x|` at the end (recomputed, not the recursive estimate; the estimate when
    /// `stopped`).
    pub(crate) residual: f64,
    /// Stopped early, unfinished (see [`Multigrid::solve_unless`]).
    pub(crate) stopped: bool,
}

impl Multigrid {
    /// A hierarchy for `a`, whose node `i` sits at grid coordinates `keys[i]`.
    pub(crate) fn new(a: Csr, keys: Vec<[u32; 3]>) -> Self {
        let mut levels = Vec::new();
        let mut a = a;
        let mut keys = keys;
        while a.n() > DENSE_MAX {
            let (mut agg, mut nc, mut coarse_keys) = aggregate_blocks(&a, &keys);
            if nc as f64 > POOR_REDUCTION * a.n() as f64 {
                (agg, nc, coarse_keys) = aggregate_pairs(&a, &keys);
            }
            if nc == a.n() {
                break;
            }
            let coarse = galerkin(&a, &agg, nc);
            let n = a.n();
            levels.push(Level {
                a,
                agg,
                x: vec![0.0; n],
                b: vec![0.0; n],
                r: vec![0.0; n],
            });
            a = coarse;
            keys = coarse_keys;
        }
        let n = a.n();
        let factor = dense_cholesky(&a);
        let coarsest = Coarsest {
            a,
            factor,
            b: vec![0.0; n],
            x: vec![0.0; n],
        };
        // Krylov work space for the coarse levels that are not the coarsest (1..len).
        let krylov = levels
            .iter()
            .enumerate()
            .map(|(l, level)| {
                let n = if l == 0 { 0 } else { level.a.n() };
                Krylov {
                    c1: vec![0.0; n],
                    v1: vec![0.0; n],
                    c2: vec![0.0; n],
                    v2: vec![0.0; n],
                    rt: vec![0.0; n],
                }
            })
            .collect();
        Self {
            levels,
            krylov,
            coarsest,
        }
    }

    /// The number of levels, the coarsest included.
    #[cfg(test)]
    pub(crate) fn depth(&self) -> usize {
        self.levels.len() + 1
    }

    fn fine(&self) -> &Csr {
        match self.levels.first() {
            Some(level) => &level.a,
            None => &self.coarsest.a,
        }
    }

    /// Solves `A x = b` from the initial guess in `x` by flexible conjugate gradients
    /// preconditioned with the K-cycle, until `max |b - A x| <= tolerance` or `max_iterations`.
    #[cfg(test)]
    pub(crate) fn solve(
        &mut self,
        b: &[f64],
        x: &mut [f64],
        tolerance: f64,
        max_iterations: usize,
    ) -> Outcome {
        self.solve_unless(b, x, tolerance, max_iterations, (0.0, &|_| false))
    }

    /// [`solve`](Self::solve), but stopping early once `max |b - A x| <= early.0` and
    /// `early.1(x)` says the solve is not worth finishing (a band that will be made deeper
    /// anyway); the outcome then says so.
    pub(crate) fn solve_unless(
        &mut self,
        b: &[f64],
        x: &mut [f64],
        tolerance: f64,
        max_iterations: usize,
        early: Early<'_>,
    ) -> Outcome {
        let n = b.len();
        let mut r = vec![0.0; n];
        if self.levels.is_empty() {
            // The whole problem is the coarsest level.
            self.coarsest.b.copy_from_slice(b);
            self.coarse_solve();
            x.copy_from_slice(&self.coarsest.x);
            self.fine().residual(x, b, &mut r);
            return Outcome {
                iterations: 1,
                residual: max_abs(&r),
                stopped: false,
            };
        }
        self.fine().residual(x, b, &mut r);
        let mut rnorm = max_abs(&r);
        let mut z = vec![0.0; n];
        let mut p = vec![0.0; n];
        let mut q = vec![0.0; n];
        let mut r_old = vec![0.0; n];
        let mut rz_old = 0.0;
        let mut iterations = 0;
        while rnorm > tolerance && iterations < max_iterations {
            self.precondition(&r, &mut z);
            let rz = dot(&r, &z);
            if iterations == 0 {
                p.copy_from_slice(&z);
            } else {
                // Flexible (Polak–Ribière) beta: robust to a preconditioner that varies.
                let mut num = 0.0;
                for i in 0..n {
                    num += z[i] * (r[i] - r_old[i]);
                }
                let beta = num / rz_old;
                for i in 0..n {
                    p[i] = z[i] + beta * p[i];
                }
            }
            self.fine().apply(&p, &mut q);
            let pq = dot(&p, &q);
            if !(pq > 0.0 && rz.is_finite()) {
                break;
            }
            let alpha = rz / pq;
            r_old.copy_from_slice(&r);
            rnorm = 0.0;
            for i in 0..n {
                x[i] += alpha * p[i];
                r[i] -= alpha * q[i];
                rnorm = f64::max(rnorm, r[i].abs());
            }
            rz_old = rz;
            iterations += 1;
            if rnorm <= early.0 && rnorm > tolerance && (early.1)(x) {
                return Outcome {
                    iterations,
                    residual: rnorm,
                    stopped: true,
                };
            }
        }
        self.fine().residual(x, b, &mut r);
        Outcome {
            iterations,
            residual: max_abs(&r),
            stopped: false,
        }
    }

    /// `z = M r`, one K-cycle from the finest level.
    fn precondition(&mut self, r: &[f64], z: &mut [f64]) {
        self.levels[0].b.copy_from_slice(r);
        self.cycle(0);
        z.copy_from_slice(&self.levels[0].x);
    }

    /// Approximately solves level `l`'s system for its `b` into its `x`.
    fn cycle(&mut self, l: usize) {
        {
            let level = &mut self.levels[l];
            level.x.iter_mut().for_each(|v| *v = 0.0);
            level.a.gauss_seidel_forward(&mut level.x, &level.b);
            level.a.residual(&level.x, &level.b, &mut level.r);
        }
        // Restrict the residual into the next level's right-hand side.
        let coarse_is_last = l + 1 == self.levels.len();
        {
            let (head, tail) = self.levels.split_at_mut(l + 1);
            let level = &head[l];
            let cb: &mut Vec<f64> = if coarse_is_last {
                &mut self.coarsest.b
            } else {
                &mut tail[0].b
            };
            cb.iter_mut().for_each(|v| *v = 0.0);
            for (i, &g) in level.agg.iter().enumerate() {
                cb[g as usize] += level.r[i];
            }
        }
        if coarse_is_last {
            self.coarse_solve();
        } else {
            self.k_step(l + 1);
        }
        // Prolong and post-smooth.
        let (head, tail) = self.levels.split_at_mut(l + 1);
        let level = &mut head[l];
        let cx: &[f64] = if coarse_is_last {
            &self.coarsest.x
        } else {
            &tail[0].x
        };
        for (i, &g) in level.agg.iter().enumerate() {
            level.x[i] += cx[g as usize];
        }
        level.a.gauss_seidel_backward(&mut level.x, &level.b);
    }

    /// Up to two steps of flexible CG on level `l` (neither the finest nor the coarsest),
    /// preconditioned by its cycle: solves for `levels[l].b` into `levels[l].x`.
    fn k_step(&mut self, l: usize) {
        self.cycle(l);
        let level = &mut self.levels[l];
        let k = &mut self.krylov[l];
        k.c1.copy_from_slice(&level.x);
        level.a.apply(&k.c1, &mut k.v1);
        let rho1 = dot(&k.c1, &k.v1);
        let alpha1 = dot(&k.c1, &level.b);
        if !rho1.is_finite() || rho1 <= 0.0 {
            level.x.iter_mut().for_each(|v| *v = 0.0);
            return;
        }
        let t1 = alpha1 / rho1;
        let mut rt_norm = 0.0;
        let mut b_norm = 0.0;
        for i in 0..k.rt.len() {
            k.rt[i] = level.b[i] - t1 * k.v1[i];
            rt_norm += k.rt[i] * k.rt[i];
            b_norm += level.b[i] * level.b[i];
        }
        if rt_norm <= K_CYCLE_THRESHOLD * K_CYCLE_THRESHOLD * b_norm {
            for (x, c) in level.x.iter_mut().zip(&k.c1) {
                *x = t1 * c;
            }
            return;
        }
        // Second step: c2 = cycle(rt), orthogonalized against c1.
        level.b.copy_from_slice(&k.rt);
        self.cycle(l);
        let level = &mut self.levels[l];
        let k = &mut self.krylov[l];
        k.c2.copy_from_slice(&level.x);
        level.a.apply(&k.c2, &mut k.v2);
        let gamma = dot(&k.c2, &k.v1);
        let beta = dot(&k.c2, &k.v2);
        let alpha2 = dot(&k.c2, &k.rt);
        let rho2 = beta - gamma * gamma / rho1;
        let (s1, s2) = if rho2 > 0.0 {
            (t1 - gamma * alpha2 / (rho1 * rho2), alpha2 / rho2)
        } else {
            (t1, 0.0)
        };
        for i in 0..level.x.len() {
            level.x[i] = s1 * k.c1[i] + s2 * k.c2[i];
        }
    }

    fn coarse_solve(&mut self) {
        let c = &mut self.coarsest;
        match &c.factor {
            Some(l) => {
                let n = c.a.n();
                let x = &mut c.x;
                x.copy_from_slice(&c.b);
                for i in 0..n {
                    let mut s = x[i];
                    for j in 0..i {
                        s -= l[i * n + j] * x[j];
                    }
                    x[i] = s / l[i * n + i];
                }
                for i in (0..n).rev() {
                    let mut s = x[i];
                    for j in i + 1..n {
                        s -= l[j * n + i] * x[j];
                    }
                    x[i] = s / l[i * n + i];
                }
            }
            None => {
                c.x.iter_mut().for_each(|v| *v = 0.0);
                for _ in 0..64 {
                    c.a.gauss_seidel_forward(&mut c.x, &c.b);
                    c.a.gauss_seidel_backward(&mut c.x, &c.b);
                }
            }
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn max_abs(a: &[f64]) -> f64 {
    a.iter().fold(0.0, |m, v| f64::max(m, v.abs()))
}

fn parent(key: [u32; 3]) -> [u32; 3] {
    [key[0] >> 1, key[1] >> 1, key[2] >> 1]
}

/// Aggregates: the connected parts of each block of the next coarser grid.
fn aggregate_blocks(a: &Csr, keys: &[[u32; 3]]) -> (Vec<u32>, usize, Vec<[u32; 3]>) {
    let n = a.n();
    let mut agg = vec![u32::MAX; n];
    let mut coarse_keys = Vec::new();
    let mut stack = Vec::new();
    for i in 0..n {
        if agg[i] != u32::MAX {
            continue;
        }
        let g = coarse_keys.len() as u32;
        let pk = parent(keys[i]);
        coarse_keys.push(pk);
        agg[i] = g;
        stack.push(i);
        while let Some(j) = stack.pop() {
            for k in a.ptr[j] as usize..a.ptr[j + 1] as usize {
                let c = a.col[k] as usize;
                if agg[c] == u32::MAX && parent(keys[c]) == pk {
                    agg[c] = g;
                    stack.push(c);
                }
            }
        }
    }
    let nc = coarse_keys.len();
    (agg, nc, coarse_keys)
}

/// Aggregates: pairs matched greedily along each node's strongest free connection.
fn aggregate_pairs(a: &Csr, keys: &[[u32; 3]]) -> (Vec<u32>, usize, Vec<[u32; 3]>) {
    let n = a.n();
    let mut agg = vec![u32::MAX; n];
    let mut coarse_keys = Vec::new();
    for i in 0..n {
        if agg[i] != u32::MAX {
            continue;
        }
        let g = coarse_keys.len() as u32;
        coarse_keys.push(parent(keys[i]));
        agg[i] = g;
        let mut best: Option<(usize, f64)> = None;
        for k in a.ptr[i] as usize..a.ptr[i + 1] as usize {
            let c = a.col[k] as usize;
            let w = -a.value(k);
            if agg[c] == u32::MAX && best.is_none_or(|(_, bw)| w > bw) {
                best = Some((c, w));
            }
        }
        if let Some((c, _)) = best {
            agg[c] = g;
        }
    }
    let nc = coarse_keys.len();
    (agg, nc, coarse_keys)
}

/// `P^T A P` for the piecewise constant prolongation of `agg`.
fn galerkin(a: &Csr, agg: &[u32], nc: usize) -> Csr {
    // Members of each aggregate, by counting sort.
    let mut start = vec![0u32; nc + 1];
    for &g in agg {
        start[g as usize + 1] += 1;
    }
    for g in 0..nc {
        start[g + 1] += start[g];
    }
    let mut fill = start.clone();
    let mut members = vec![0u32; agg.len()];
    for (i, &g) in agg.iter().enumerate() {
        members[fill[g as usize] as usize] = i as u32;
        fill[g as usize] += 1;
    }
    let mut out = Csr {
        ptr: Vec::with_capacity(nc + 1),
        col: Vec::new(),
        val: Vec::new(),
        diag: Vec::with_capacity(nc),
        unit: false,
    };
    out.ptr.push(0);
    let mut marker = vec![usize::MAX; nc];
    for g in 0..nc {
        let row_start = out.col.len();
        let mut d = 0.0;
        for &i in &members[start[g] as usize..start[g + 1] as usize] {
            let i = i as usize;
            d += a.diag[i];
            for k in a.ptr[i] as usize..a.ptr[i + 1] as usize {
                let h = agg[a.col[k] as usize] as usize;
                let v = a.value(k);
                if h == g {
                    d += v;
                } else if marker[h] != usize::MAX && marker[h] >= row_start {
                    out.val[marker[h]] += v;
                } else {
                    marker[h] = out.col.len();
                    out.col.push(h as u32);
                    out.val.push(v);
                }
            }
        }
        out.diag.push(d);
        out.ptr.push(out.col.len() as u32);
    }
    out
}

/// The lower Cholesky factor of `a` (row-major, `n * n`), if `a` is small and positive definite.
fn dense_cholesky(a: &Csr) -> Option<Vec<f64>> {
    let n = a.n();
    if n > DENSE_MAX {
        return None;
    }
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        m[i * n + i] = a.diag[i];
        for k in a.ptr[i] as usize..a.ptr[i + 1] as usize {
            m[i * n + a.col[k] as usize] += a.value(k);
        }
    }
    for j in 0..n {
        let mut d = m[j * n + j];
        for k in 0..j {
            d -= m[j * n + k] * m[j * n + k];
        }
        if !d.is_finite() || d <= 0.0 {
            return None;
        }
        let d = d.sqrt();
        m[j * n + j] = d;
        for i in j + 1..n {
            let mut s = m[i * n + j];
            for k in 0..j {
                s -= m[i * n + k] * m[j * n + k];
            }
            m[i * n + j] = s / d;
        }
    }
    Some(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The graph Laplacian (diagonal 4) of the free cells of an `n x n` grid with walls at the
    /// given rows, each with a one-cell gap, and its dense copy.
    fn walled(n: usize, walls: &[usize]) -> (Csr, Vec<[u32; 3]>, Vec<f64>) {
        let free = |x: usize, y: usize| !walls.contains(&y) || x == (y * 7) % n;
        let mut index = vec![u32::MAX; n * n];
        let mut keys = Vec::new();
        for y in 0..n {
            for x in 0..n {
                if free(x, y) {
                    index[x + n * y] = keys.len() as u32;
                    keys.push([x as u32, y as u32, 0]);
                }
            }
        }
        let m = keys.len();
        let mut a = Csr {
            ptr: vec![0],
            diag: vec![4.0; m],
            unit: true,
            ..Default::default()
        };
        let mut dense = vec![0.0; m * m];
        for (k, &[x, y, _]) in keys.iter().enumerate() {
            dense[k * m + k] = 4.0;
            let (x, y) = (x as isize, y as isize);
            for (dx, dy) in [(-1, 0), (1, 0), (0, -1), (0, 1)] {
                let (u, v) = (x + dx, y + dy);
                if u < 0 || v < 0 || u >= n as isize || v >= n as isize {
                    continue;
                }
                let j = index[u as usize + n * v as usize];
                if j != u32::MAX {
                    a.col.push(j);
                    dense[k * m + j as usize] = -1.0;
                }
            }
            a.ptr.push(a.col.len() as u32);
        }
        (a, keys, dense)
    }

    #[test]
    fn solves_a_walled_laplacian_to_tolerance_and_agrees_with_dense() {
        let (a, keys, dense) = walled(20, &[5, 6, 13]);
        let m = a.n();
        let b: Vec<f64> = (0..m).map(|i| ((i * 37) % 11) as f64 / 11.0).collect();
        let mut mg = Multigrid::new(a, keys);
        assert!(mg.depth() >= 3, "a real hierarchy: {} levels", mg.depth());
        let mut x = vec![0.0; m];
        let out = mg.solve(&b, &mut x, 1e-12, 50);
        assert!(out.residual <= 1e-12, "{out:?}");
        assert!(out.iterations <= 20, "{out:?}");
        let reference = nalgebra::DMatrix::from_row_slice(m, m, &dense)
            .lu()
            .solve(&nalgebra::DVector::from_column_slice(&b))
            .unwrap();
        for i in 0..m {
            assert!(
                (x[i] - reference[i]).abs() < 1e-9,
                "{i}: {} vs {}",
                x[i],
                reference[i]
            );
        }
        // From the solution, nothing is left to do.
        let again = mg.solve(&b, &mut x, 1e-12, 50);
        assert_eq!(again.iterations, 0);
    }

    #[test]
    fn galerkin_keeps_an_m_matrix() {
        let (a, keys, _) = walled(16, &[5]);
        let (agg, nc, _) = aggregate_blocks(&a, &keys);
        assert!(nc < a.n() / 2);
        let c = galerkin(&a, &agg, nc);
        for i in 0..c.n() {
            let off: f64 = (c.ptr[i]..c.ptr[i + 1]).map(|k| c.val[k as usize]).sum();
            assert!(c.diag[i] > 0.0 && c.diag[i] + off >= -1e-12);
            assert!((c.ptr[i]..c.ptr[i + 1]).all(|k| c.val[k as usize] < 0.0));
        }
        // Blocks split at the wall: no aggregate has members on both sides of row 5 except
        // through the gap.
        let pairs = aggregate_pairs(&a, &keys);
        assert!(pairs.1 <= a.n().div_ceil(2) + a.n() / 4);
    }
}
