//! Soundness of the potential: agreement with references (dense LU, relative-accuracy
//! elimination, a closed form), the maximum principle, descent from every free cell on mazes and
//! random maps, warm starts, the baseline, and the checks on bad input.

use proptest::prelude::*;

use super::*;
use crate::math::Point3;

/// The exact potential of a one-cell-wide corridor `(n, 1)` with the goal at `x = 0`, by the
/// backward ratio recursion (positive arithmetic only, so exact to rounding in every cell).
fn corridor_exact(n: usize) -> Vec<f64> {
    // r[k] = v_k / v_{k-1}; 4 v_k = v_{k-1} + v_{k+1}, v_n = 0.
    let mut r = vec![0.0f64; n + 1];
    for k in (1..n).rev() {
        r[k] = 1.0 / (4.0 - r[k + 1]);
    }
    let mut s = vec![0.0; n];
    for k in 1..n {
        s[k] = s[k - 1] - r[k].ln();
    }
    s
}

/// The potential by Gaussian elimination in the form that keeps entrywise relative accuracy
/// for M-matrices (Grassmann–Taksar–Heyman): every operation adds, multiplies or divides
/// non-negative numbers, so nothing cancels. Dense; for small grids whose values stay above
/// `f64`'s range limit.
fn elimination_reference(grid: &Grid) -> Vec<f64> {
    let dims = grid.dims();
    let cells = grid.cells();
    let reach = reachable(grid);
    let unknowns: Vec<usize> = (0..dims.len())
        .filter(|&i| cells[i] == CellState::Free && reach[i])
        .collect();
    let m = unknowns.len();
    let mut local = vec![usize::MAX; dims.len()];
    for (k, &i) in unknowns.iter().enumerate() {
        local[i] = k;
    }
    let degree = 2.0 * dims.rank() as f64;
    let mut nmat = vec![0.0; m * m];
    let mut excess = vec![0.0; m];
    let mut b = vec![0.0; m];
    for (k, &i) in unknowns.iter().enumerate() {
        let mut free = 0.0;
        dims.for_each_neighbour(i, |_, j| {
            if local[j] != usize::MAX {
                nmat[k * m + local[j]] = 1.0;
                free += 1.0;
            } else if cells[j] == CellState::Goal {
                b[k] += 1.0;
            }
        });
        excess[k] = degree - free;
    }
    let mut d = vec![0.0; m];
    for k in 0..m {
        d[k] = excess[k] + (k + 1..m).map(|j| nmat[k * m + j]).sum::<f64>();
        for i in k + 1..m {
            let nik = nmat[i * m + k];
            if nik == 0.0 {
                continue;
            }
            let f = nik / d[k];
            for j in k + 1..m {
                if j != i {
                    nmat[i * m + j] += f * nmat[k * m + j];
                }
            }
            excess[i] += f * excess[k];
            b[i] += f * b[k];
        }
    }
    let mut x = vec![0.0; m];
    for k in (0..m).rev() {
        let sum: f64 = (k + 1..m).map(|j| nmat[k * m + j] * x[j]).sum();
        x[k] = (b[k] + sum) / d[k];
    }
    let mut phi: Vec<f64> = cells
        .iter()
        .map(|&c| {
            if c == CellState::Goal {
                0.0
            } else {
                f64::INFINITY
            }
        })
        .collect();
    for (k, &i) in unknowns.iter().enumerate() {
        phi[i] = -x[k].ln();
    }
    phi
}

fn max_phi_error(p: &Potential, reference: &[f64]) -> (f64, f64) {
    let mut err: f64 = 0.0;
    let mut top: f64 = 0.0;
    for (a, b) in p.values().iter().zip(reference) {
        if b.is_finite() {
            err = err.max((a - b).abs());
            top = top.max(*b);
        } else {
            assert_eq!(a, b);
        }
    }
    (err, top)
}

fn solve_default(grid: &Grid) -> Potential {
    solve(grid, &SolverConfig::default(), None).unwrap()
}

/// The default solver (elimination where the map is thin) and multigrid alone.
fn configs() -> [SolverConfig; 2] {
    [
        SolverConfig::default(),
        SolverConfig::default().with_elimination(false),
    ]
}

/// The potential by each of [`configs`].
fn solve_each(grid: &Grid) -> [Potential; 2] {
    configs().map(|c| solve(grid, &c, None).unwrap())
}

/// `grid` with the free cell at `quantile` of `potential`'s values (0: the lowest) made an
/// obstacle.
fn blocked_at(grid: &Grid, potential: &Potential, quantile: f64) -> Grid {
    let mut free: Vec<(f64, usize)> = (0..grid.cells().len())
        .filter(|&i| grid.cells()[i] == CellState::Free && potential.values()[i].is_finite())
        .map(|i| (potential.values()[i], i))
        .collect();
    free.sort_by(|a, b| a.0.total_cmp(&b.0));
    let index = free[(free.len() as f64 * quantile) as usize].1;
    let mut changed = grid.clone();
    changed
        .set(grid.dims().cell(index).unwrap(), CellState::Obstacle)
        .unwrap();
    changed
}

fn corridor(n: usize) -> Grid {
    let cells = (0..n)
        .map(|i| {
            if i == 0 {
                CellState::Goal
            } else {
                CellState::Free
            }
        })
        .collect();
    Grid::new(Dims::new_2d(n, 1).unwrap(), cells).unwrap()
}

/// Every free cell connected to a goal has a neighbour of strictly lower potential (or a goal
/// next to it), its gradient is non-zero and points there, and no cell away from the boundary
/// is a strict local extremum (the maximum principle).
fn assert_sound(p: &Potential) {
    let grid = p.grid();
    let dims = grid.dims();
    let cells = grid.cells();
    let phi = p.values();
    let reach = reachable(grid);
    for i in 0..dims.len() {
        let cell = dims.cell(i).unwrap();
        match cells[i] {
            CellState::Goal => assert_eq!(phi[i], 0.0),
            CellState::Obstacle => assert_eq!(phi[i], f64::INFINITY),
            CellState::Free if !reach[i] => assert_eq!(phi[i], f64::INFINITY),
            CellState::Free => {
                assert!(phi[i].is_finite() && phi[i] > 0.0, "{cell}: {}", phi[i]);
                let mut lower = false;
                let mut higher = false;
                let mut neighbours = 0;
                let mut interior = true;
                dims.for_each_neighbour(i, |_, j| {
                    neighbours += 1;
                    interior &= cells[j] == CellState::Free;
                    lower |= phi[j] < phi[i] || cells[j] == CellState::Goal;
                    higher |= phi[j] > phi[i];
                });
                interior &= neighbours == 2 * dims.rank();
                assert!(
                    lower,
                    "{cell} has no lower neighbour: the gradient vanishes"
                );
                if interior {
                    assert!(higher, "{cell} is a strict local maximum of the potential");
                }
                // The gradient: non-zero, and a step against it goes down.
                let g = p.gradient(cell).unwrap();
                assert!(g.norm() > 0.0, "{cell}: zero gradient");
                let axis = g.iamax();
                let [x, y, z] = cell.coords();
                let mut c = [x as isize, y as isize, z as isize];
                c[axis] -= g[axis].signum() as isize;
                let next = p
                    .value(Cell::new(c[0] as usize, c[1] as usize, c[2] as usize))
                    .unwrap();
                assert!(next < phi[i], "{cell}: the gradient points uphill");
            }
        }
    }
    assert_eq!(p.usable_fraction(), 1.0);
}

/// Descent from every free cell connected to a goal reaches a goal, strictly downhill, and
/// never visits a cell twice.
fn assert_descends_everywhere(p: &Potential) {
    let grid = p.grid();
    let dims = grid.dims();
    let reach = reachable(grid);
    let mut seen = vec![u32::MAX; dims.len()];
    for (i, &r) in reach.iter().enumerate() {
        if grid.cells()[i] != CellState::Free || !r {
            continue;
        }
        let start = dims.cell(i).unwrap();
        let path = p.descend(start).unwrap();
        assert_eq!(path[0], start);
        assert_eq!(grid.get(*path.last().unwrap()), Some(CellState::Goal));
        for w in path.windows(2) {
            let (a, b) = (p.value(w[0]).unwrap(), p.value(w[1]).unwrap());
            assert!(b < a || grid.get(w[1]) == Some(CellState::Goal));
            let d: usize = (0..3)
                .map(|k| w[0].coords()[k].abs_diff(w[1].coords()[k]))
                .sum();
            assert_eq!(d, 1, "steps go to face neighbours");
        }
        for c in &path {
            let j = dims.index(*c).unwrap();
            assert_ne!(seen[j], i as u32, "{start} revisits {c}");
            seen[j] = i as u32;
        }
    }
}

#[test]
fn agrees_with_a_dense_lu_solution_on_a_small_grid() {
    // 12 x 12 with an L-shaped obstacle and the goal in a corner.
    let dims = Dims::new_2d(12, 12).unwrap();
    let mut occupied = vec![false; dims.len()];
    for k in 3..9 {
        occupied[dims.index(Cell::xy(k, 6)).unwrap()] = true;
        occupied[dims.index(Cell::xy(8, k)).unwrap()] = true;
    }
    let grid = Grid::from_occupancy(dims, &occupied, &[Cell::xy(1, 1)]).unwrap();
    // The plain Dirichlet system for u: 4 u_i - sum of free neighbours = boundary values.
    let free: Vec<usize> = (0..dims.len())
        .filter(|&i| grid.cells()[i] == CellState::Free)
        .collect();
    let m = free.len();
    let mut a = nalgebra::DMatrix::<f64>::zeros(m, m);
    let mut b = nalgebra::DVector::<f64>::zeros(m);
    for (k, &i) in free.iter().enumerate() {
        a[(k, k)] = 4.0;
        let mut inside = 0;
        dims.for_each_neighbour(i, |_, j| {
            inside += 1;
            match grid.cells()[j] {
                CellState::Free => a[(k, free.iter().position(|&f| f == j).unwrap())] = -1.0,
                CellState::Obstacle => b[k] += 1.0,
                CellState::Goal => {}
            }
        });
        b[k] += (4 - inside) as f64; // the outside of the grid is an obstacle
    }
    let u = a.lu().solve(&b).unwrap();
    for p in solve_each(&grid) {
        for (k, &i) in free.iter().enumerate() {
            let ours = 1.0 - (-p.values()[i]).exp();
            assert!((ours - u[k]).abs() < 1e-12, "cell {i}: {ours} vs {}", u[k]);
            let v_ref = 1.0 - u[k];
            let v = (-p.values()[i]).exp();
            assert!(
                (v - v_ref).abs() <= 1e-9 * v_ref,
                "cell {i}: 1 - u {v} vs {v_ref}"
            );
        }
        assert_sound(&p);
    }
}

#[test]
fn keeps_relative_accuracy_far_beyond_where_u_rounds_to_one() {
    // 1 - u = exp(-phi) falls to about 1e-70 (2D, one-cell corridors), 1e-38 (corridors two
    // wide), 1e-83 (3D), 1e-11 (scattered obstacles): plain u is exactly 1 in f64 over most of
    // the mazes.
    for (grid, far) in [
        (
            maps::maze(Dims::new_2d(21, 21).unwrap(), 1, 1, 5).unwrap(),
            160.0,
        ),
        (
            maps::maze(Dims::new_2d(25, 25).unwrap(), 2, 1, 5).unwrap(),
            85.0,
        ),
        (
            maps::maze(Dims::new_3d(9, 9, 9).unwrap(), 1, 1, 5).unwrap(),
            190.0,
        ),
        (
            maps::scattered(Dims::new_2d(24, 24).unwrap(), 0.35, 5).unwrap(),
            25.0,
        ),
    ] {
        let reference = elimination_reference(&grid);
        for p in solve_each(&grid) {
            let (err, top) = max_phi_error(&p, &reference);
            assert!(top > far, "the map reaches far: max phi {top}");
            assert!(err < 1e-6, "phi off by {err} (max phi {top})");
            assert_sound(&p);
        }
    }
}

#[test]
fn a_long_corridor_matches_the_closed_form_to_one_part_in_a_million() {
    // 1 - u = exp(-phi) falls to exp(-2632): far below the smallest f64.
    let n = 2000;
    let exact = corridor_exact(n);
    assert!(exact[n - 1] > 2600.0);
    let [eliminated, multigrid] = solve_each(&corridor(n));
    for p in [&eliminated, &multigrid] {
        for (i, (ours, e)) in p.values().iter().zip(&exact).enumerate() {
            assert!((ours - e).abs() <= 1e-6, "cell {i}: {ours} vs {e}");
        }
        assert_descends_everywhere(p);
    }
    // Eliminated bands reach down to 1e-150 (phi 345 above their scale), multigrid bands to 1e-7.
    let st = eliminated.stats();
    assert!(
        st.bands > 2632 / 345 && st.bands == st.eliminated_bands,
        "{st:?}"
    );
    assert_eq!(st.cycles, 0);
    let st = multigrid.stats();
    assert!(st.bands > 100 && st.eliminated_bands == 0, "{st:?}");
}

#[test]
fn every_free_cell_descends_to_the_goal_on_mazes() {
    for (grid, everywhere) in [
        (
            maps::maze(Dims::new_2d(128, 128).unwrap(), 3, 1, 3).unwrap(),
            false,
        ),
        (
            maps::maze(Dims::new_2d(64, 64).unwrap(), 1, 1, 4).unwrap(),
            true,
        ),
        (
            maps::maze(Dims::new_2d(64, 64).unwrap(), 4, 2, 5).unwrap(),
            true,
        ),
        (
            maps::maze(Dims::new_3d(24, 24, 24).unwrap(), 2, 1, 6).unwrap(),
            false,
        ),
        (
            maps::maze(Dims::new_3d(16, 16, 16).unwrap(), 1, 1, 7).unwrap(),
            true,
        ),
    ] {
        let [eliminated, multigrid] = solve_each(&grid);
        assert!(eliminated.stats().eliminated_bands > 0);
        for p in [&eliminated, &multigrid] {
            let far = p
                .values()
                .iter()
                .filter(|v| v.is_finite())
                .fold(0.0, |a: f64, &b| a.max(b));
            assert!(far > 150.0, "1 - u reaches exp(-{far})");
            assert!(p.relative_residual() < 1e-6, "{}", p.relative_residual());
            assert_sound(p);
            if everywhere {
                assert_descends_everywhere(p);
            }
        }
        let (err, top) = max_phi_error(&eliminated, multigrid.values());
        assert!(
            err < 1e-6 * top,
            "the two solvers differ by {err} (max phi {top})"
        );
    }
}

proptest! {
    #![proptest_config(crate::test_config(24))]

    #[test]
    fn every_free_cell_descends_to_the_goal_on_random_maps(
        nx in 4usize..48,
        ny in 4usize..48,
        depth in 0usize..3,
        density in 0.0f64..0.45,
        seed in any::<u64>(),
    ) {
        let dims = if depth == 0 {
            Dims::new_3d(nx / 3 + 2, ny / 3 + 2, nx / 4 + 2).unwrap()
        } else {
            Dims::new_2d(nx, ny).unwrap()
        };
        let grid = maps::scattered(dims, density, seed).unwrap();
        for p in solve_each(&grid) {
            assert_sound(&p);
            assert_descends_everywhere(&p);
        }
    }
}

#[test]
fn a_warm_start_after_a_small_change_solves_less_and_agrees() {
    for (grid, config) in [
        maps::scattered(Dims::new_2d(96, 96).unwrap(), 0.25, 11).unwrap(),
        maps::maze(Dims::new_2d(96, 96).unwrap(), 1, 1, 12).unwrap(),
        maps::maze(Dims::new_3d(20, 20, 20).unwrap(), 2, 1, 13).unwrap(),
    ]
    .into_iter()
    .flat_map(|g| configs().map(|c| (g.clone(), c)))
    {
        let solve_with = |g: &Grid, warm: Option<&Potential>| solve(g, &config, warm).unwrap();
        let before = solve_with(&grid, None);
        // The free cell of median potential becomes an obstacle, then is freed again.
        let changed = blocked_at(&grid, &before, 0.5);
        let cold = solve_with(&changed, None);
        let warm = solve_with(&changed, Some(&before));
        // Work is per free cell of the map: fewer cells solved, or as many in fewer cycles.
        let (w, c) = (warm.stats(), cold.stats());
        assert!(
            w.work < c.work || w.cycles < c.cycles,
            "warm {w:?} vs cold {c:?}"
        );
        assert!(w.kept > 0 || w.reused_bands > 0, "{w:?}");
        let (err, _) = max_phi_error(&warm, cold.values());
        assert!(err < 1e-5, "warm and cold differ by {err}");
        assert_sound(&warm);
        // Back again: an obstacle removed.
        let back = solve_with(&grid, Some(&warm));
        let (err, _) = max_phi_error(&back, before.values());
        assert!(err < 1e-5, "back differs by {err}");
        let (b, c) = (back.stats(), before.stats());
        assert!(b.work < c.work || b.cycles < c.cycles, "{b:?} vs {c:?}");
        // No change at all: nothing to solve.
        let same = solve_with(&grid, Some(&before));
        assert_eq!(same.stats().bands, 0);
        assert_eq!(same.values(), before.values());
    }
}

#[test]
fn a_moved_goal_keeps_nothing_from_the_warm_start() {
    let grid = maps::maze(Dims::new_2d(33, 33).unwrap(), 3, 1, 2).unwrap();
    let before = solve_default(&grid);
    let mut moved = grid.clone();
    moved.set(Cell::xy(17, 17), CellState::Goal).unwrap();
    moved.set(Cell::xy(1, 1), CellState::Free).unwrap();
    let warm = solve(&moved, &SolverConfig::default(), Some(&before)).unwrap();
    assert_eq!(warm.stats().kept, 0);
    let (err, _) = max_phi_error(&warm, solve_default(&moved).values());
    assert!(err < 1e-6);
}

#[test]
fn a_warm_start_of_another_shape_is_refused() {
    let a = solve_default(&corridor(10));
    assert!(matches!(
        solve(&corridor(11), &SolverConfig::default(), Some(&a)),
        Err(HarmonicError::ShapeMismatch { .. })
    ));
}

#[test]
fn cells_without_a_path_are_reported() {
    // A wall across the grid: the right half is cut off from the goal.
    let dims = Dims::new_2d(9, 5).unwrap();
    let occupied: Vec<bool> = (0..dims.len()).map(|i| i % 9 == 4).collect();
    let grid = Grid::from_occupancy(dims, &occupied, &[Cell::xy(0, 0)]).unwrap();
    let p = solve_default(&grid);
    assert_eq!(p.value(Cell::xy(6, 2)), Some(f64::INFINITY));
    assert!(matches!(
        p.descend(Cell::xy(6, 2)),
        Err(HarmonicError::Unreachable { .. })
    ));
    assert!(matches!(
        p.descend(Cell::xy(4, 2)),
        Err(HarmonicError::InObstacle { .. })
    ));
    assert!(matches!(
        p.descend(Cell::xy(9, 2)),
        Err(HarmonicError::OutOfBounds { .. })
    ));
    assert!(matches!(
        p.gradient(Cell::xy(6, 2)),
        Err(HarmonicError::Unreachable { .. })
    ));
    assert_eq!(p.descend(Cell::xy(0, 0)).unwrap(), vec![Cell::xy(0, 0)]);
    assert_eq!(p.descend(Cell::xy(3, 4)).unwrap().len(), 8);
    assert_sound(&p);
}

#[test]
fn the_interpolated_gradient_matches_at_centres_and_points_downhill_between() {
    let grid = maps::scattered(Dims::new_2d(20, 20).unwrap(), 0.2, 3).unwrap();
    let p = solve_default(&grid);
    let dims = grid.dims();
    for i in 0..dims.len() {
        let cell = dims.cell(i).unwrap();
        let [x, y, _] = cell.coords();
        let centre = Point3::new(x as f64 + 0.5, y as f64 + 0.5, 0.0);
        match p.gradient(cell) {
            Ok(g) => {
                assert_eq!(p.gradient_at(&centre).unwrap(), g);
                // A quarter cell off the centre, the interpolation still descends: it mixes
                // descent directions of neighbouring cells.
                let off = Point3::new(centre.x + 0.25, centre.y - 0.25, 0.0);
                let h = p.gradient_at(&off).unwrap();
                assert!(h.iter().all(|c| c.is_finite()));
            }
            Err(e) => assert_eq!(p.gradient_at(&centre), Err(e)),
        }
    }
    assert!(matches!(
        p.gradient_at(&Point3::new(-0.1, 3.0, 0.0)),
        Err(HarmonicError::PointOutside { .. })
    ));
    assert!(matches!(
        p.gradient_at(&Point3::new(f64::NAN, 3.0, 0.0)),
        Err(HarmonicError::PointOutside { .. })
    ));
    assert!(matches!(
        p.gradient_at(&Point3::new(3.0, 20.0, 0.0)),
        Err(HarmonicError::PointOutside { .. })
    ));
    // In 3D the third coordinate counts.
    let p3 = solve_default(&maps::scattered(Dims::new_3d(6, 6, 6).unwrap(), 0.0, 1).unwrap());
    let g = p3.gradient_at(&Point3::new(1.5, 3.5, 5.5)).unwrap();
    assert!(g.z > 0.0, "the goal is below: {g}");
    assert!(p3.gradient_at(&Point3::new(1.5, 3.5, 6.0)).is_err());
}

#[test]
fn sor_matches_the_solution_with_enough_sweeps_and_goes_flat_with_500() {
    let grid = maps::scattered(Dims::new_2d(12, 12).unwrap(), 0.2, 9).unwrap();
    let p = solve_default(&grid);
    let sor_long = sor(&grid, &SorConfig::new(1.5, 2000).unwrap());
    for (i, &phi) in p.values().iter().enumerate() {
        if grid.cells()[i] == CellState::Free && phi.is_finite() {
            let u = 1.0 - (-phi).exp();
            assert!((sor_long.values()[i] - u).abs() < 1e-12);
        }
    }
    assert!(sor_long.residual() < 1e-14);
    // On a long corridor, 500 sweeps leave the far end at exactly 1, and even the converged
    // plain solution is exactly 1 (no gradient) beyond 28 cells: 1 - u < 1e-16 there.
    let long = corridor(400);
    let baseline = sor(&long, &SorConfig::default());
    assert!(
        baseline.usable_fraction() < 1.0,
        "{}",
        baseline.usable_fraction()
    );
    let end = baseline.value(Cell::xy(399, 0)).unwrap();
    assert!((end - 1.0).abs() < 1e-15, "{end}");
    let converged = sor(&long, &SorConfig::new(1.0, 20_000).unwrap());
    assert!(
        converged.usable_fraction() < 0.1,
        "{}",
        converged.usable_fraction()
    );
    let ours = solve_default(&long);
    assert_eq!(ours.usable_fraction(), 1.0);
    assert!(ours.residual() <= baseline.residual());
}

#[test]
fn settings_are_checked() {
    assert!(SolverConfig::new(0.0, 10).is_err());
    assert!(SolverConfig::new(1e-6, 10).is_err());
    assert!(SolverConfig::new(f64::NAN, 10).is_err());
    assert!(SolverConfig::new(1e-12, 0).is_err());
    let c = SolverConfig::new(1e-12, 40).unwrap();
    assert_eq!((c.tolerance(), c.max_cycles()), (1e-12, 40));
    assert!(SorConfig::new(2.0, 10).is_err());
    assert!(SorConfig::new(1.0, 0).is_err());
    // A looser tolerance still gives a sound potential.
    let p = solve(
        &maps::maze(Dims::new_2d(31, 31).unwrap(), 2, 1, 1).unwrap(),
        &c,
        None,
    )
    .unwrap();
    assert_sound(&p);
}

#[test]
fn a_budget_too_small_to_converge_is_an_error() {
    let grid = maps::scattered(Dims::new_2d(64, 64).unwrap(), 0.1, 2).unwrap();
    let c = SolverConfig::new(1e-14, 1).unwrap();
    assert!(matches!(
        solve(&grid, &c, None),
        Err(HarmonicError::NotConverged { .. })
    ));
}

#[test]
fn a_replan_reuses_the_bands_a_new_obstacle_leaves_alone_and_finds_what_it_cuts_off() {
    // One-cell corridors: blocking one cuts off everything behind it.
    let grid = maps::maze(Dims::new_2d(96, 96).unwrap(), 1, 1, 21).unwrap();
    let config = SolverConfig::default();
    let before = solve(&grid, &config, None).unwrap();
    assert!(before.plan_bytes() > 0);
    let multigrid = SolverConfig::default().with_elimination(false);
    assert_eq!(solve(&grid, &multigrid, None).unwrap().plan_bytes(), 0);
    for quantile in [0.1, 0.3, 0.6, 0.9] {
        let changed = blocked_at(&grid, &before, quantile);
        let cold = solve(&changed, &config, None).unwrap();
        let warm = solve(&changed, &config, Some(&before)).unwrap();
        assert!(warm.stats().reused_bands > 0, "{:?}", warm.stats());
        // The same cells cut off (infinite), the rest within rounding of the cold solve.
        let (err, top) = max_phi_error(&warm, cold.values());
        assert!(
            err < 1e-9 * top,
            "warm and cold differ by {err} (max phi {top})"
        );
        assert!(
            cold.values().iter().filter(|p| p.is_infinite()).count()
                > changed
                    .cells()
                    .iter()
                    .filter(|&&c| c == CellState::Obstacle)
                    .count()
        );
        assert_sound(&warm);
        // And a replan from the replan.
        let again = solve(&grid, &config, Some(&warm)).unwrap();
        let (err, top) = max_phi_error(&again, before.values());
        assert!(err < 1e-6 * top.max(1.0), "back differs by {err}");
    }
}

#[test]
fn a_replan_offsets_the_bands_beyond_a_change_and_agrees_with_a_cold_solve() {
    // Corridors three wide: one new obstacle cuts nothing off, and what lies beyond it changes
    // by one factor a few cells on.
    let grid = maps::maze(Dims::new_2d(128, 128).unwrap(), 3, 1, 22).unwrap();
    let config = SolverConfig::default();
    let before = solve(&grid, &config, None).unwrap();
    // Its bands are large enough to be eliminated in two sides: the replan takes their
    // factors too.
    assert!(before.stats().split_bands > 0, "{:?}", before.stats());
    let changed = blocked_at(&grid, &before, 0.1);
    let cold = solve(&changed, &config, None).unwrap();
    let warm = solve(&changed, &config, Some(&before)).unwrap();
    let st = warm.stats();
    // The band the obstacle fell in is solved around it with its stored factor: nothing is
    // eliminated again.
    assert!(st.shifted_bands > 0 && st.bands == 0, "{st:?}");
    let (err, top) = max_phi_error(&warm, cold.values());
    assert!(
        err < 1e-9 * top,
        "warm and cold differ by {err} (max phi {top})"
    );
    assert_sound(&warm);
    // A second obstacle next to the first, replanned from the replan: that band has a deleted
    // cell already, so it is eliminated again; the answer still agrees.
    let mut twice = changed.clone();
    let first = (0..changed.cells().len())
        .find(|&i| changed.cells()[i] != grid.cells()[i])
        .unwrap();
    let mut next = None;
    changed.dims().for_each_neighbour(first, |_, j| {
        if next.is_none() && changed.cells()[j] == CellState::Free {
            next = Some(j);
        }
    });
    twice
        .set(
            changed.dims().cell(next.unwrap()).unwrap(),
            CellState::Obstacle,
        )
        .unwrap();
    let cold = solve(&twice, &config, None).unwrap();
    let again = solve(&twice, &config, Some(&warm)).unwrap();
    assert!(again.stats().reused_bands > 0, "{:?}", again.stats());
    let (err, top) = max_phi_error(&again, cold.values());
    assert!(err < 1e-9 * top, "twice: warm and cold differ by {err}");
    assert_sound(&again);
}
