//! Seeded maps to plan on: corridor mazes, rooms with doors and scattered obstacles, and scattered
//! obstacles in 2D and 3D, and a long spiral corridor in 2D. Tests, benchmarks and examples use
//! the same ones, so a figure can be reproduced from its seed.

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

/// Rooms `room` cells across on a lattice, between walls one cell thick, a door `door` cells
/// wide in the middle of every wall between two rooms (so the rooms form loops, not a tree),
/// obstacles scattered in the rooms with probability `density`, and the goal in the centre of
/// the room nearest the grid's centre. Cells beyond the last whole room are walls.
///
/// Fails unless `1 <= door <= room` and `0 <= density < 1`, or when not one room fits.
pub fn rooms(
    dims: Dims,
    room: usize,
    door: usize,
    density: f64,
    seed: u64,
) -> Result<Grid, HarmonicError> {
    if !(0.0..1.0).contains(&density) {
        return Err(HarmonicError::InvalidSetting {
            name: "the obstacle density",
            value: density,
        });
    }
    if door == 0 || door > room {
        return Err(HarmonicError::InvalidSetting {
            name: "the door width",
            value: door as f64,
        });
    }
    let rank = dims.rank();
    let shape = dims.shape();
    let pitch = room + 1;
    if shape[..rank].iter().any(|&n| n < pitch + 1) {
        return Err(HarmonicError::MapTooSmall { shape });
    }
    let door_lo = (room - door) / 2;
    let mut end = [1usize; 3];
    for a in 0..rank {
        end[a] = (shape[a] - 1) / pitch * pitch;
    }
    let mut rng = SplitMix64(seed);
    let mut cells = Vec::with_capacity(dims.len());
    for i in 0..dims.len() {
        let c = dims.cell(i).map(|c| c.coords()).unwrap_or_default();
        let walls: Vec<usize> = (0..rank)
            .filter(|&a| c[a].is_multiple_of(pitch) || c[a] > end[a])
            .collect();
        let state = match walls.as_slice() {
            [] => {
                if rng.unit() < density {
                    CellState::Obstacle
                } else {
                    CellState::Free
                }
            }
            // A door: in one wall between two rooms, in the middle of it along the others.
            &[a] if c[a] > 0 && c[a] < end[a] => {
                let in_door = (0..rank)
                    .filter(|&b| b != a)
                    .all(|b| (door_lo..door_lo + door).contains(&(c[b] % pitch - 1)));
                if in_door {
                    CellState::Free
                } else {
                    CellState::Obstacle
                }
            }
            _ => CellState::Obstacle,
        };
        cells.push(state);
    }
    let mut goal = [0usize; 3];
    for a in 0..rank {
        let rooms_across = (shape[a] - 1) / pitch;
        goal[a] = (shape[a] / 2 / pitch).min(rooms_across - 1) * pitch + 1 + room / 2;
    }
    if let Some(i) = dims.index(Cell::new(goal[0], goal[1], goal[2])) {
        cells[i] = CellState::Goal;
    }
    Grid::new(dims, cells)
}

/// A square spiral corridor `corridor` cells wide between walls `wall` thick, wound from the
/// goal at the grid's centre out to its edges: concentric square walls, each with a gap, and
/// beside each gap a radial wall that sends the way around the whole ring to the next gap.
/// 2D grids only.
///
/// Fails when `corridor` or `wall` is 0, on a 3D grid, or when not one turn fits.
pub fn spiral(dims: Dims, corridor: usize, wall: usize) -> Result<Grid, HarmonicError> {
    let shape = dims.shape();
    let (nx, ny) = (shape[0], shape[1]);
    let (cx, cy) = (nx / 2, ny / 2);
    let half = cx.min(cy);
    let pitch = corridor + wall;
    if corridor == 0 || wall == 0 || dims.rank() != 2 || half < corridor + pitch + wall {
        return Err(HarmonicError::MapTooSmall { shape });
    }
    // Ring k (from 0) is the wall at Chebyshev distances [r_k, r_k + wall) from the centre.
    let ring_start = |k: usize| corridor + k * pitch;
    let rings = (half - corridor - wall) / pitch + 1;
    // Ring k's gap spans x in [gap_k, gap_k + corridor) on its top side; the radial wall
    // right of it crosses the corridor outside ring k.
    let gap = |k: usize| cx + k * pitch - corridor / 2;
    let mut cells = vec![CellState::Free; dims.len()];
    for y in 0..ny {
        for x in 0..nx {
            let d = x.abs_diff(cx).max(y.abs_diff(cy));
            let k = d.saturating_sub(corridor) / pitch;
            let in_ring = d >= corridor && k < rings && d < ring_start(k) + wall;
            let top = y < cy && cy - y == d;
            let blocked = if in_ring {
                // The gap in the top side of ring k.
                !(top && (gap(k)..gap(k) + corridor).contains(&x))
            } else if top && d >= corridor + wall {
                // In the corridor outside ring k (on the top side): the radial wall.
                let k = (d - corridor - wall) / pitch;
                let edge = gap(k) + corridor;
                k + 1 < rings && cy - y == d && (edge..edge + wall).contains(&x)
            } else {
                false
            };
            if blocked {
                cells[x + y * nx] = CellState::Obstacle;
            }
        }
    }
    cells[cx + cy * nx] = CellState::Goal;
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

    /// Free cells (and goals) not connected to a goal.
    fn cut_off(g: &Grid) -> usize {
        let reach = crate::harmonic::reachable(g);
        (0..g.cells().len())
            .filter(|&i| g.cells()[i] != CellState::Obstacle && !reach[i])
            .count()
    }

    #[test]
    fn rooms_connect_through_their_doors() {
        for dims in [
            Dims::new_2d(40, 31).unwrap(),
            Dims::new_3d(19, 19, 12).unwrap(),
        ] {
            let g = rooms(dims, 8, 2, 0.0, 1).unwrap();
            assert_eq!(g.goal_count(), 1);
            assert_eq!(cut_off(&g), 0);
            assert_eq!(g, rooms(dims, 8, 2, 0.0, 1).unwrap());
            let cluttered = rooms(dims, 8, 2, 0.2, 1).unwrap();
            let free = |g: &Grid| g.cells().iter().filter(|&&c| c == CellState::Free).count();
            assert!(free(&cluttered) < free(&g));
        }
        let dims = Dims::new_2d(40, 40).unwrap();
        assert!(rooms(dims, 8, 0, 0.0, 1).is_err());
        assert!(rooms(dims, 8, 9, 0.0, 1).is_err());
        assert!(rooms(dims, 8, 2, 1.0, 1).is_err());
        assert!(rooms(Dims::new_2d(9, 40).unwrap(), 8, 2, 0.0, 1).is_err());
    }

    #[test]
    fn a_spiral_is_one_long_way_round() {
        let dims = Dims::new_2d(64, 64).unwrap();
        let g = spiral(dims, 3, 1).unwrap();
        assert_eq!(cut_off(&g), 0);
        // Breadth-first distance from the goal to the corner: about the spiral's length, far
        // more than the straight line.
        let goal = dims.index(Cell::xy(32, 32)).unwrap();
        let mut dist = vec![usize::MAX; dims.len()];
        dist[goal] = 0;
        let mut queue = std::collections::VecDeque::from([goal]);
        while let Some(i) = queue.pop_front() {
            dims.for_each_neighbour(i, |_, j| {
                if g.cells()[j] != CellState::Obstacle && dist[j] == usize::MAX {
                    dist[j] = dist[i] + 1;
                    queue.push_back(j);
                }
            });
        }
        let corner = dist[dims.index(Cell::xy(0, 0)).unwrap()];
        assert!(corner > 700, "the corner is {corner} steps away");
        assert!(spiral(Dims::new_3d(64, 64, 4).unwrap(), 3, 1).is_err());
        assert!(spiral(Dims::new_2d(8, 8).unwrap(), 3, 1).is_err());
        assert!(spiral(dims, 0, 1).is_err());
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
