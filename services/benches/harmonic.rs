//! The harmonic planner against the baseline public planners use, in one run.
//!
//! The maps (all seeded, `harmonic::maps`):
//! - `harmonic_2d`: a 512 x 512 corridor maze (corridors 3 cells wide, walls 1, goal in a
//!   corner); `harmonic_3d`: a 64^3 corridor maze (corridors 2 wide, walls 1) — the two maps
//!   of the planner's targets;
//! - `rooms_2d`: 512 x 512 of rooms 30 across with doors 4 wide and 10% scattered obstacles;
//!   `rooms_3d`: 64^3 of rooms 14 across, doors 3, 10% obstacles (open space: multigrid);
//! - `spiral_2d`: a 512 x 512 square spiral, corridor 3, wall 1 (one way of about 65 000
//!   cells);
//! - `maze_1024`: a 1024 x 1024 maze, corridors 3; `maze_128`: a 128^3 maze, corridors 2.
//!
//! What is timed on each:
//! - `ours`: [`harmonic::solve`] from scratch;
//! - `ours_multigrid`: the same with every band by multigrid (no elimination: the solver
//!   before elimination came);
//! - `ours_warm`: after the free cell of median potential became an obstacle, warm-started
//!   from the potential before;
//! - `sor_500` (the first two maps): 500 sweeps of SOR with `omega = 1.9` on the plain
//!   Dirichlet problem (the iCub planner's budget).
//!
//! After criterion's own report it prints the medians, the ratios, and for each solution its
//! residual and the fraction of free cells whose gradient is usable (a neighbour is strictly
//! lower). It writes the grids for `scripts/bench_harmonic.py`, which times scipy and pyamg on
//! them. Run: `cargo bench -p cb-services --bench harmonic`.

use std::hint::black_box;
use std::path::{Path, PathBuf};

use cb_services::harmonic::{
    self, CellState, Dims, Grid, Potential, SolverConfig, SorConfig, SorSolution,
};
use criterion::Criterion;

struct Case {
    group: &'static str,
    grid: Grid,
    changed: Grid,
    sor: bool,
}

fn cases(config: &SolverConfig) -> Vec<Case> {
    use harmonic::maps;
    let d2 = |n| Dims::new_2d(n, n).expect("dims");
    let d3 = |n| Dims::new_3d(n, n, n).expect("dims");
    let maps = [
        ("harmonic_2d", maps::maze(d2(512), 3, 1, 1)),
        ("harmonic_3d", maps::maze(d3(64), 2, 1, 1)),
        ("rooms_2d", maps::rooms(d2(512), 30, 4, 0.1, 1)),
        ("spiral_2d", maps::spiral(d2(512), 3, 1)),
        ("maze_1024", maps::maze(d2(1024), 3, 1, 2)),
        ("rooms_3d", maps::rooms(d3(64), 14, 3, 0.1, 1)),
        ("maze_128", maps::maze(d3(128), 2, 1, 2)),
    ];
    maps.into_iter()
        .enumerate()
        .map(|(k, (group, grid))| {
            let grid = grid.expect("map");
            // A small change of the world: the free cell of median potential becomes an
            // obstacle (half the map lies beyond it and must be solved again).
            let p = harmonic::solve(&grid, config, None).expect("solve");
            let mut free: Vec<(f64, usize)> = (0..grid.cells().len())
                .filter(|&i| grid.cells()[i] == CellState::Free && p.values()[i].is_finite())
                .map(|i| (p.values()[i], i))
                .collect();
            free.sort_by(|a, b| a.0.total_cmp(&b.0));
            let median = grid.dims().cell(free[free.len() / 2].1).expect("a cell");
            let mut changed = grid.clone();
            changed.set(median, CellState::Obstacle).expect("set");
            Case {
                group,
                grid,
                changed,
                sor: k < 2,
            }
        })
        .collect()
}

/// Writes a case's grid as `<group>.cells` (one byte a cell in `Dims::index` order: 0 free,
/// 1 obstacle, 2 goal) and `<group>.json` (shape, our median time and residual).
fn export(dir: &Path, case: &Case, ours: &Potential, median: Option<f64>) {
    let bytes: Vec<u8> = case
        .grid
        .cells()
        .iter()
        .map(|c| match c {
            CellState::Free => 0,
            CellState::Obstacle => 1,
            CellState::Goal => 2,
        })
        .collect();
    let meta = serde_json::json!({
        "shape": case.grid.dims().shape(),
        "ours_seconds": median.map(|ns| ns / 1e9),
        "ours_residual": ours.residual(),
        "ours_usable": ours.usable_fraction(),
    });
    let written = std::fs::write(dir.join(format!("{}.cells", case.group)), bytes)
        .and_then(|()| std::fs::write(dir.join(format!("{}.json", case.group)), meta.to_string()));
    if let Err(e) = written {
        println!("  cannot export {}: {e}", case.group);
    }
}

fn median_ns(dir: &Path, group: &str, id: &str) -> Option<f64> {
    let text = std::fs::read_to_string(dir.join(group).join(id).join("new/estimates.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["median"]["point_estimate"].as_f64()
}

/// The fraction of free cells where the plain harmonic function `u = 1 - exp(-phi)` is 1 in
/// `f64`: where a plain Dirichlet solution has no gradient at all.
fn flat_fraction(p: &Potential) -> f64 {
    let cells = p.grid().cells();
    let (mut free, mut flat) = (0usize, 0usize);
    for (i, &phi) in p.values().iter().enumerate() {
        if cells[i] == CellState::Free && phi.is_finite() {
            free += 1;
            flat += usize::from(1.0 - (-phi).exp() == 1.0);
        }
    }
    flat as f64 / free.max(1) as f64
}

fn main() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/criterion");
    let mut c = Criterion::default()
        .output_directory(&dir)
        .sample_size(10)
        .configure_from_args();
    let config = SolverConfig::default();
    let sor_config = SorConfig::default();
    let cases = cases(&config);
    let mut results: Vec<(Potential, Potential, Option<SorSolution>)> = Vec::new();
    for case in &cases {
        let ours = harmonic::solve(&case.grid, &config, None).expect("solve");
        let warm = harmonic::solve(&case.changed, &config, Some(&ours)).expect("warm solve");
        let mut group = c.benchmark_group(case.group);
        group.bench_function("ours", |b| {
            b.iter(|| harmonic::solve(black_box(&case.grid), &config, None).expect("solve"))
        });
        let multigrid = config.with_elimination(false);
        group.bench_function("ours_multigrid", |b| {
            b.iter(|| harmonic::solve(black_box(&case.grid), &multigrid, None).expect("solve"))
        });
        group.bench_function("ours_warm", |b| {
            b.iter(|| {
                harmonic::solve(black_box(&case.changed), &config, Some(&ours)).expect("solve")
            })
        });
        if case.sor {
            group.bench_function("sor_500", |b| {
                b.iter(|| harmonic::sor(black_box(&case.grid), &sor_config))
            });
        }
        group.finish();
        let sor = case.sor.then(|| harmonic::sor(&case.grid, &sor_config));
        results.push((ours, warm, sor));
    }
    c.final_summary();

    println!("\nmedians (ms):");
    for case in &cases {
        for id in ["ours", "ours_multigrid", "ours_warm", "sor_500"] {
            if id == "sor_500" && !case.sor {
                continue;
            }
            match median_ns(&dir, case.group, id) {
                Some(ns) => println!("  {}/{id:<14} {:>10.2}", case.group, ns / 1e6),
                None => println!("  {}/{id:<14} (not run)", case.group),
            }
        }
    }
    println!("\nratios and soundness:");
    for (case, (ours, warm, sor)) in cases.iter().zip(&results) {
        let g = case.group;
        let shape = case.grid.dims().shape();
        println!("  {g} {shape:?}:");
        if let (Some(o), Some(s)) = (median_ns(&dir, g, "ours"), median_ns(&dir, g, "sor_500")) {
            println!("    ours / sor_500          = {:.3}", o / s);
        }
        if let (Some(o), Some(m)) = (
            median_ns(&dir, g, "ours"),
            median_ns(&dir, g, "ours_multigrid"),
        ) {
            println!("    ours / ours_multigrid   = {:.3}", o / m);
        }
        if let (Some(w), Some(o)) = (median_ns(&dir, g, "ours_warm"), median_ns(&dir, g, "ours")) {
            println!("    ours_warm / ours        = {:.3}", w / o);
        }
        let st = ours.stats();
        println!(
            "    ours:    residual {:.1e} (relative {:.1e}), usable gradient in {:.4} of free cells; {} bands ({} eliminated, {} of them in two sides at once), {} cycles, work {:.2} x one solve",
            ours.residual(),
            ours.relative_residual(),
            ours.usable_fraction(),
            st.bands,
            st.eliminated_bands,
            st.split_bands,
            st.cycles,
            st.work
        );
        println!(
            "    warm:    work {:.2} (cold: {:.2}), {} cycles (cold: {}), {} cells kept, usable {:.4}",
            warm.stats().work,
            st.work,
            warm.stats().cycles,
            st.cycles,
            warm.stats().kept,
            warm.usable_fraction()
        );
        if let Some(sor) = sor {
            println!(
                "    sor_500: residual {:.1e}, usable gradient in {:.4} of free cells",
                sor.residual(),
                sor.usable_fraction()
            );
        }
        println!(
            "    plain Dirichlet u is exactly 1 (flat) in f64 in {:.4} of free cells",
            flat_fraction(ours)
        );
    }
    // The same grids for scripts/bench_harmonic.py (scipy and pyamg on the plain problem).
    let maps = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/harmonic-maps");
    if std::fs::create_dir_all(&maps).is_ok() {
        for (case, (ours, _, _)) in cases.iter().zip(&results) {
            export(&maps, case, ours, median_ns(&dir, case.group, "ours"));
        }
        println!(
            "\n  grids written to {} for scripts/bench_harmonic.py",
            maps.display()
        );
    }
}
