use cb_services::harmonic::{self, Dims, SolverConfig, maps};
use std::time::Instant;
fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(30);
    let which = std::env::args().nth(2).unwrap_or("maze3".into());
    let grid = match which.as_str() {
        "maze3" => maps::maze(Dims::new_3d(64, 64, 64).unwrap(), 2, 1, 1),
        "maze2" => maps::maze(Dims::new_2d(512, 512).unwrap(), 3, 1, 1),
        "spiral" => maps::spiral(Dims::new_2d(512, 512).unwrap(), 3, 1),
        "maze1024" => maps::maze(Dims::new_2d(1024, 1024).unwrap(), 3, 1, 2),
        "maze128" => maps::maze(Dims::new_3d(128, 128, 128).unwrap(), 2, 1, 2),
        "rooms2" => maps::rooms(Dims::new_2d(512, 512).unwrap(), 30, 4, 0.1, 1),
        "floor" => maps::scattered(Dims::new_2d(80, 60).unwrap(), 0.05, 3),
        "rooms3" => maps::rooms(Dims::new_3d(64, 64, 64).unwrap(), 14, 3, 0.1, 1),
        _ => panic!("map"),
    }
    .unwrap();
    let config = SolverConfig::default();
    let mut times = Vec::new();
    let mut h = 0u64;
    let mut st = String::new();
    for _ in 0..n {
        let t = Instant::now();
        let p = harmonic::solve(&grid, &config, None).unwrap();
        times.push(t.elapsed().as_secs_f64() * 1e3);
        if times.len() < n {
            continue;
        }
        h = p.values().iter().fold(0u64, |h, v| {
            h.wrapping_mul(0x100000001b3).wrapping_add(v.to_bits())
        });
        st = format!(
            "{:?} residual {:.1e} usable {}",
            p.stats(),
            p.relative_residual(),
            p.usable_fraction()
        );
    }
    times.sort_by(f64::total_cmp);
    println!(
        "{which}: median {:.2} ms  min {:.2}  hash {h:x}\n  {st}",
        times[n / 2],
        times[0]
    );
}
