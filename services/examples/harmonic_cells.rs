//! Solves a grid exported by `cargo bench -p cb-services --bench harmonic` (`<map>.cells`, one
//! byte a cell: 0 free, 1 obstacle, 2 goal; `<map>.json`, its shape) once untimed, as a
//! warm-up (criterion warms up too), then several times, and prints the median and fastest
//! solve as JSON. `scripts/bench_harmonic.py` runs it between its runs
//! of scipy and pyamg, so that ours and theirs are timed in the same minutes of the same
//! machine.
//!
//! `harmonic_cells <map path without extension> [solves]`

use std::time::Instant;

use cb_services::harmonic::{self, CellState, Dims, Grid, SolverConfig};

fn main() {
    let mut args = std::env::args().skip(1);
    let Some(stem) = args.next() else {
        eprintln!("usage: harmonic_cells <map path without extension> [solves]");
        std::process::exit(2);
    };
    let solves: usize = match args.next().map(|s| s.parse()) {
        None => 5,
        Some(Ok(n)) if n > 0 => n,
        Some(_) => {
            eprintln!("solves: a positive whole number");
            std::process::exit(2);
        }
    };
    let read = |ext: &str| {
        std::fs::read(format!("{stem}.{ext}")).unwrap_or_else(|e| {
            eprintln!("cannot read {stem}.{ext}: {e}");
            std::process::exit(1);
        })
    };
    let meta: serde_json::Value = serde_json::from_slice(&read("json")).unwrap_or_else(|e| {
        eprintln!("{stem}.json: {e}");
        std::process::exit(1);
    });
    let shape: Vec<usize> = meta["shape"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|v| v.as_u64())
                .map(|v| v as usize)
                .collect()
        })
        .unwrap_or_default();
    let dims = match shape[..] {
        [nx, ny, 1] => Dims::new_2d(nx, ny),
        [nx, ny, nz] => Dims::new_3d(nx, ny, nz),
        _ => {
            eprintln!("{stem}.json: no shape [nx, ny, nz]");
            std::process::exit(1);
        }
    };
    let cells = read("cells")
        .iter()
        .map(|&b| match b {
            0 => CellState::Free,
            2 => CellState::Goal,
            _ => CellState::Obstacle,
        })
        .collect();
    let grid = dims.and_then(|d| Grid::new(d, cells)).unwrap_or_else(|e| {
        eprintln!("{stem}: {e}");
        std::process::exit(1);
    });
    let config = SolverConfig::default();
    let mut times = Vec::with_capacity(solves);
    let mut residual = 0.0;
    for k in 0..=solves {
        let t = Instant::now();
        let p = harmonic::solve(&grid, &config, None).unwrap_or_else(|e| {
            eprintln!("{stem}: {e}");
            std::process::exit(1);
        });
        if k > 0 {
            times.push(t.elapsed().as_secs_f64());
        }
        residual = p.residual();
    }
    times.sort_by(f64::total_cmp);
    println!(
        "{}",
        serde_json::json!({
            "median_s": times[times.len() / 2],
            "min_s": times[0],
            "residual": residual,
        })
    );
}
