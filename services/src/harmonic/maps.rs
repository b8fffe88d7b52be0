//! Seeded maps to plan on: corridor mazes and scattered obstacles, in 2D and 3D. Tests,
//! benchmarks and examples use the same ones, so a figure can be reproduced from its seed.

use super::{Cell, CellState, Dims, Grid, HarmonicError};

/// SplitMix64: a small, fast, seeded generator (enough for maps; not for statistics).
#[derive(Clone, Debug)]
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A perfect maze (one route between any two places, found by a seeded depth-first search) of
/// corridors `corridor` cells wide between walls `wall` cells thick, with the goal in the corner
/// cell `(wall, wall[, wall])`. Cells left over at the far edges are walls.
///
/// Fails when `corridor` is 0 or not even one maze cell fits.
pub fn maze(dims: Dims, corridor: usize, wall: usize, seed: u64) -> Result<Grid, HarmonicError> {
    let rank = dims.rank();
    let shape = dims.shape();
    let pitch = corridor + wall;
    let m: Vec<usize> = (0..rank)
        .map(|a| shape[a].saturating_sub(wall) / pitch.max(1))
        .collect();
    if corridor == 0 || m.contains(&0) {
        return Err(HarmonicError::MapTooSmall { shape });
    }
    let mut cells = vec![CellState::Obstacle; dims.len()];
    let strides = dims.strides();
    // Fill the free box [lo, hi) of grid coordinates.
    let mut carve = |lo: [usize; 3], hi: [usize; 3]| {
        for z in lo[2]..hi[2] {
            for y in lo[1]..hi[1] {
                for x in lo[0]..hi[0] {
                    cells[x + y * strides[1] + z * strides[2]] = CellState::Free;
                }
            }
        }
    };
    let lattice = |c: [usize; 3]| -> ([usize; 3], [usize; 3]) {
        let mut lo = [0; 3];
        let mut hi = [1; 3];
        for a in 0..rank {
            lo[a] = wall + c[a] * pitch;
            hi[a] = lo[a] + corridor;
        }
        (lo, hi)
    };
    let mut mm = [1usize; 3];
    mm[..rank].copy_from_slice(&m);
    let count = mm[0] * mm[1] * mm[2];
    let id = |c: [usize; 3]| c[0] + mm[0] * (c[1] + mm[1] * c[2]);
    let mut visited = vec![false; count];
    let mut rng = SplitMix64(seed);
    let start = [0usize; 3];
    visited[0] = true;
    let (lo, hi) = lattice(start);
    carve(lo, hi);
    let mut stack = vec![start];
    let mut options = Vec::with_capacity(6);
    while let Some(&c) = stack.last() {
        options.clear();
        for a in 0..rank {
            if c[a] > 0 {
                let mut n = c;
                n[a] -= 1;
                if !visited[id(n)] {
                    options.push(n);
                }
            }
            if c[a] + 1 < mm[a] {
                let mut n = c;
                n[a] += 1;
                if !visited[id(n)] {
                    options.push(n);
                }
            }
        }
        if options.is_empty() {
            stack.pop();
            continue;
        }
        let n = options[rng.below(options.len())];
        visited[id(n)] = true;
        let (a_lo, a_hi) = lattice(c);
        let (b_lo, b_hi) = lattice(n);
        let mut lo = [0; 3];
        let mut hi = [0; 3];
        for a in 0..3 {
            lo[a] = a_lo[a].min(b_lo[a]);
            hi[a] = a_hi[a].max(b_hi[a]);
        }
        carve(lo, hi);
        stack.push(n);
    }
    let goal = if rank == 2 {
        Cell::xy(wall, wall)
    } else {
        Cell::new(wall, wall, wall)
    };
    if let Some(i) = dims.index(goal) {
        cells[i] = CellState::Goal;
    }
    Grid::new(dims, cells)
}

/// Obstacles scattered independently in each cell with probability `density`, the goal in the
/// centre cell (kept free). Parts of free space cut off from the goal are left as they fall.
///
/// Fails unless `0 <= density < 1`.
pub fn scattered(dims: Dims, density: f64, seed: u64) -> Result<Grid, HarmonicError> {
    if !(0.0..1.0).contains(&density) {
        return Err(HarmonicError::InvalidSetting {
            name: "the obstacle density",
            value: density,
        });
    }
    let mut rng = SplitMix64(seed);
    let mut cells: Vec<CellState> = (0..dims.len())
        .map(|_| {
            if rng.unit() < density {
                CellState::Obstacle
            } else {
                CellState::Free
            }
        })
        .collect();
    let [nx, ny, nz] = dims.shape();
    let centre = Cell::new(nx / 2, ny / 2, nz / 2);
    if let Some(i) = dims.index(centre) {
        cells[i] = CellState::Goal;
    }
    Grid::new(dims, cells)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mazes_are_perfect_and_seeded() {
        let dims = Dims::new_2d(21, 17).unwrap();
        let a = maze(dims, 1, 1, 7).unwrap();
        assert_eq!(a, maze(dims, 1, 1, 7).unwrap());
        assert_ne!(a, maze(dims, 1, 1, 8).unwrap());
        // A perfect maze of 1-wide corridors is a tree: free cells = edges + 1.
        let free: Vec<usize> = (0..dims.len())
            .filter(|&i| a.cells()[i] != CellState::Obstacle)
            .collect();
        let mut edges = 0;
        for &i in &free {
            dims.for_each_neighbour(i, |_, j| {
                if j > i && a.cells()[j] != CellState::Obstacle {
                    edges += 1;
                }
            });
        }
        assert_eq!(free.len(), edges + 1);
        assert!(matches!(
            maze(Dims::new_2d(2, 9).unwrap(), 1, 1, 0),
            Err(HarmonicError::MapTooSmall { .. })
        ));
        assert!(maze(Dims::new_3d(9, 9, 9).unwrap(), 1, 1, 0).is_ok());
    }

    #[test]
    fn scattered_maps_check_their_density() {
        let dims = Dims::new_2d(8, 8).unwrap();
        assert!(scattered(dims, 1.0, 0).is_err());
        assert!(scattered(dims, f64::NAN, 0).is_err());
        let g = scattered(dims, 0.3, 1).unwrap();
        assert_eq!(g.get(Cell::xy(4, 4)), Some(CellState::Goal));
    }
}
