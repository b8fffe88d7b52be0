"""The harmonic planner's Python baselines: the grids of `cargo bench -p cb-services --bench
harmonic` (written to target/harmonic-maps/) solved as the plain Dirichlet Laplace problem
(u = 1 on obstacles and outside, 0 on the goal) with scipy's sparse direct solver and with pyamg,
to the residual our solver reached, in this process; then the ratio of our median time to each.

It also counts the free cells where the result is flat in f64 (1 - u < 1e-15): the gradient
there is rounding noise, whatever the solver.

Run after the Rust benchmark:
    target/py/bin/pip install -r scripts/bench-requirements.txt
    target/py/bin/python scripts/bench_harmonic.py
"""

import json
import pathlib
import sys
import time

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

MAPS = pathlib.Path(__file__).resolve().parent.parent / "target" / "harmonic-maps"


def laplacian(cells, shape):
    """The 5- or 7-point Laplacian over the free cells, with Dirichlet values folded into b."""
    nx, ny, nz = shape
    grid = cells.reshape((nz, ny, nx))
    free = grid == 0
    index = -np.ones(grid.shape, dtype=np.int64)
    index[free] = np.arange(free.sum())
    n = int(free.sum())
    rows, cols, vals = [np.arange(n)], [np.arange(n)], [np.full(n, float(2 * (3 if nz > 1 else 2)))]
    b = np.zeros(n)
    z, y, x = np.nonzero(free)
    me = index[z, y, x]
    offsets = [(0, 0, 1), (0, 0, -1), (0, 1, 0), (0, -1, 0)] + ([(1, 0, 0), (-1, 0, 0)] if nz > 1 else [])
    for dz, dy, dx in offsets:
        zz, yy, xx = z + dz, y + dy, x + dx
        inside = (zz >= 0) & (zz < nz) & (yy >= 0) & (yy < ny) & (xx >= 0) & (xx < nx)
        state = np.ones_like(me)  # outside: obstacle
        state[inside] = grid[zz[inside], yy[inside], xx[inside]]
        nb = np.full_like(me, -1)
        nb[inside] = index[zz[inside], yy[inside], xx[inside]]
        is_free = nb >= 0
        rows.append(me[is_free]); cols.append(nb[is_free]); vals.append(-np.ones(is_free.sum()))
        b[me[state == 1]] += 1.0  # u = 1 on obstacles and outside; goals add 0
    a = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    return a, b, index, free


def flat_fraction(u, a, b):
    """Free cells where 1 - u < 1e-15: below f64's resolution near 1, so what is left of the
    gradient there is rounding noise."""
    return float(np.mean(1.0 - u < 1e-15))


def main():
    cases = sorted(MAPS.glob("*.json"))
    if not cases:
        sys.exit(f"no grids in {MAPS}: run `cargo bench -p cb-services --bench harmonic` first")
    for meta_path in cases:
        meta = json.loads(meta_path.read_text())
        shape = meta["shape"]
        cells = np.fromfile(meta_path.with_suffix(".cells"), dtype=np.uint8)
        a, b, _, _ = laplacian(cells, shape)
        name = meta_path.stem
        print(f"{name} {shape}: {a.shape[0]} unknowns")
        ours = meta.get("ours_seconds")
        target = max(meta["ours_residual"], 1e-15)

        t = time.perf_counter()
        u_direct = spla.spsolve(a.tocsc(), b)
        direct_s = time.perf_counter() - t
        res_direct = float(np.abs(a @ u_direct - b).max())

        t = time.perf_counter()
        ml = pyamg.smoothed_aggregation_solver(a, symmetry="symmetric")
        residuals = []
        u_amg = ml.solve(b, tol=1e-14, accel="cg", maxiter=500, residuals=residuals)
        amg_s = time.perf_counter() - t
        res_amg = float(np.abs(a @ u_amg - b).max())

        print(f"  scipy direct: {direct_s:.3f} s, max residual {res_direct:.1e}, flat in {flat_fraction(u_direct, a, b):.4f} of free cells")
        print(f"  pyamg (SA + CG): {amg_s:.3f} s, max residual {res_amg:.1e} (ours {target:.1e}), flat in {flat_fraction(u_amg, a, b):.4f}")
        if ours:
            print(f"  ours: {ours:.3f} s, usable gradient in {meta['ours_usable']:.4f} of free cells")
            best = min(direct_s, amg_s)
            print(f"  ours / scipy direct = {ours / direct_s:.2f}, ours / pyamg = {ours / amg_s:.2f}, "
                  f"ours / the better = {ours / best:.2f} (target on the two mazes: at most 0.20, 5x faster)")


if __name__ == "__main__":
    main()
