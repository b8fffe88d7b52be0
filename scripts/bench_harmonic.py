"""The harmonic planner's Python baselines: the grids of `cargo bench -p cb-services --bench
harmonic` (written to target/harmonic-maps/) solved as the plain Dirichlet Laplace problem
(u = 1 on obstacles and outside, 0 on the goal) with scipy's sparse direct solver and with pyamg,
to the residual our solver reached, in this process; then the ratio of our median time to each.

The three are timed in turn, `RUNS` rounds a map: in each, scipy once, pyamg once, and ours
(`services/examples/harmonic_cells`, built here: in a process of its own, one solve of the grid
to warm up, then the median of three). Each figure is the median over the rounds, so ours and theirs are timed in the same
minutes: on these shared machines one solver's time moved by up to 1.6x from one minute to the
next. Criterion's median of ours, from the Rust benchmark's run, is printed beside it.

It also counts the free cells where the result is flat in f64 (1 - u < 1e-15): the gradient
there is rounding noise, whatever the solver.

Run after the Rust benchmark:
    target/py/bin/pip install -r scripts/bench-requirements.txt
    target/py/bin/python scripts/bench_harmonic.py
"""

import json
import pathlib
import subprocess
import sys
import time

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

ROOT = pathlib.Path(__file__).resolve().parent.parent
MAPS = ROOT / "target" / "harmonic-maps"
OURS = ROOT / "target" / "release" / "examples" / "harmonic_cells"
# Rounds a map: scipy, pyamg and ours each timed once a round.
RUNS = 5


def timed(solve):
    """The time of one call of `solve`, and its result."""
    t = time.perf_counter()
    result = solve()
    return time.perf_counter() - t, result


def ours_time(stem):
    """Our median time over three solves of the map (after one to warm up), in a process of its own."""
    out = subprocess.run([str(OURS), str(stem), "3"], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)["median_s"]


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
    subprocess.run(["cargo", "build", "--quiet", "--release", "-p", "cb-services", "--example", "harmonic_cells"],
                   cwd=ROOT, check=True)
    for meta_path in cases:
        meta = json.loads(meta_path.read_text())
        shape = meta["shape"]
        cells = np.fromfile(meta_path.with_suffix(".cells"), dtype=np.uint8)
        a, b, _, _ = laplacian(cells, shape)
        name = meta_path.stem
        print(f"{name} {shape}: {a.shape[0]} unknowns")
        criterion = meta.get("ours_seconds")
        target = max(meta["ours_residual"], 1e-15)
        a_csc = a.tocsc()

        def amg():
            ml = pyamg.smoothed_aggregation_solver(a, symmetry="symmetric")
            return ml.solve(b, tol=1e-14, accel="cg", maxiter=500)

        # Ours only on the maps criterion timed it on (the rooms are multigrid's, not timed).
        direct, pyamg_times, ours = [], [], []
        for _ in range(RUNS):
            t, u_direct = timed(lambda: spla.spsolve(a_csc, b))
            direct.append(t)
            t, u_amg = timed(amg)
            pyamg_times.append(t)
            if criterion:
                ours.append(ours_time(meta_path.with_suffix("")))
        direct_s, amg_s = float(np.median(direct)), float(np.median(pyamg_times))
        res_direct = float(np.abs(a @ u_direct - b).max())
        res_amg = float(np.abs(a @ u_amg - b).max())

        print(f"  scipy direct: {direct_s:.3f} s (median of {RUNS}; fastest {min(direct):.3f}), max residual {res_direct:.1e}, flat in {flat_fraction(u_direct, a, b):.4f} of free cells")
        print(f"  pyamg (SA + CG): {amg_s:.3f} s (median of {RUNS}; fastest {min(pyamg_times):.3f}), max residual {res_amg:.1e} (ours {target:.1e}), flat in {flat_fraction(u_amg, a, b):.4f}")
        if ours:
            ours_s = float(np.median(ours))
            print(f"  ours: {ours_s:.3f} s (median of {RUNS} rounds; fastest {min(ours):.3f}; criterion's median {criterion:.3f}), "
                  f"usable gradient in {meta['ours_usable']:.4f} of free cells")
            best = min(direct_s, amg_s)
            print(f"  ours / scipy direct = {ours_s / direct_s:.2f}, ours / pyamg = {ours_s / amg_s:.2f}, "
                  f"ours / the better = {ours_s / best:.2f} (target on the two mazes: at most 0.20, 5x faster)")


if __name__ == "__main__":
    main()
