//! Uniform 2D and 3D grids of cells: free space, obstacles and goals.

use std::fmt;

use super::HarmonicError;

/// The largest number of cells a grid may have: cell indices fit in a `u32` with room for a
/// sentinel, which halves the memory traffic of the solver's index arrays.
pub const MAX_CELLS: usize = (u32::MAX - 1) as usize;

/// The shape of a grid: `nx * ny` cells in 2D or `nx * ny * nz` in 3D, `x` varying fastest.
///
/// **Invariant**: every extent is at least 1 and the number of cells is at most [`MAX_CELLS`].
/// A 2D grid has `nz == 1` and four face neighbours per cell; a 3D grid has six, even when
/// `nz == 1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Dims {
    shape: [usize; 3],
    rank: usize,
}

impl Dims {
    /// A 2D grid of `nx * ny` cells.
    pub fn new_2d(nx: usize, ny: usize) -> Result<Self, HarmonicError> {
        Self::checked([nx, ny, 1], 2)
    }

    /// A 3D grid of `nx * ny * nz` cells.
    pub fn new_3d(nx: usize, ny: usize, nz: usize) -> Result<Self, HarmonicError> {
        Self::checked([nx, ny, nz], 3)
    }

    fn checked(shape: [usize; 3], rank: usize) -> Result<Self, HarmonicError> {
        let [nx, ny, nz] = shape;
        if shape.contains(&0) {
            return Err(HarmonicError::EmptyDimension { nx, ny, nz });
        }
        match nx.checked_mul(ny).and_then(|c| c.checked_mul(nz)) {
            Some(cells) if cells <= MAX_CELLS => Ok(Self { shape, rank }),
            _ => Err(HarmonicError::TooManyCells { nx, ny, nz }),
        }
    }

    /// `[nx, ny, nz]` (`nz == 1` in 2D).
    pub fn shape(&self) -> [usize; 3] {
        self.shape
    }

    /// 2 or 3.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// The number of cells.
    pub fn len(&self) -> usize {
        self.shape[0] * self.shape[1] * self.shape[2]
    }

    /// Never true (every extent is at least 1); here because `len` is.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Whether `cell` lies inside the grid (in 2D its `z` must be 0).
    pub fn contains(&self, cell: Cell) -> bool {
        cell.0.iter().zip(self.shape).all(|(&c, n)| c < n)
    }

    /// The linear index of `cell` (`x + nx * (y + ny * z)`), if it lies inside the grid.
    pub fn index(&self, cell: Cell) -> Option<usize> {
        let [x, y, z] = cell.0;
        let [nx, ny, _] = self.shape;
        self.contains(cell).then(|| x + nx * (y + ny * z))
    }

    /// The cell at linear index `index`, if it lies inside the grid.
    pub fn cell(&self, index: usize) -> Option<Cell> {
        let [nx, ny, _] = self.shape;
        (index < self.len()).then(|| Cell([index % nx, (index / nx) % ny, index / (nx * ny)]))
    }

    /// Index strides of the axes: `[1, nx, nx * ny]`.
    pub(crate) fn strides(&self) -> [usize; 3] {
        [1, self.shape[0], self.shape[0] * self.shape[1]]
    }

    /// The face neighbours of cell `index` into `out`, in the order of
    /// [`Dims::for_each_neighbour`]; returns how many. For a loop whose body is too large to
    /// be inlined six times over as a closure (it is then called as a function for each).
    #[inline]
    pub(crate) fn neighbours(&self, index: usize, out: &mut [usize; 6]) -> usize {
        let mut n = 0;
        self.for_each_neighbour(index, |_, j| {
            out[n] = j;
            n += 1;
        });
        n
    }

    /// Calls `f(axis, neighbour_index)` for each face neighbour of `index` inside the grid, the
    /// last axis first.
    #[inline(always)]
    pub(crate) fn for_each_neighbour(&self, index: usize, mut f: impl FnMut(usize, usize)) {
        let [nx, ny, nz] = self.shape;
        // The coordinates by one or two 32-bit divisions (every index fits: MAX_CELLS).
        let q = (index as u32 / nx as u32) as usize;
        let x = index - q * nx;
        let (y, z) = if self.rank == 3 {
            let z = (q as u32 / ny as u32) as usize;
            (q - z * ny, z)
        } else {
            (q, 0)
        };
        if self.rank == 3 {
            let s = nx * ny;
            if z > 0 {
                f(2, index - s);
            }
            if z + 1 < nz {
                f(2, index + s);
            }
        }
        if y > 0 {
            f(1, index - nx);
        }
        if y + 1 < ny {
            f(1, index + nx);
        }
        if x > 0 {
            f(0, index - 1);
        }
        if x + 1 < nx {
            f(0, index + 1);
        }
    }
}

/// A cell of a grid, by its integer coordinates (`z == 0` in 2D).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Cell([usize; 3]);

impl Cell {
    /// The cell `(x, y, z)` of a 3D grid.
    pub const fn new(x: usize, y: usize, z: usize) -> Self {
        Self([x, y, z])
    }

    /// The cell `(x, y)` of a 2D grid (`z == 0`).
    pub const fn xy(x: usize, y: usize) -> Self {
        Self([x, y, 0])
    }

    /// `[x, y, z]`.
    pub fn coords(&self) -> [usize; 3] {
        self.0
    }
}

impl fmt::Display for Cell {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [x, y, z] = self.0;
        write!(f, "({x}, {y}, {z})")
    }
}

/// What a cell holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum CellState {
    /// Free space: the potential is harmonic here.
    #[default]
    Free,
    /// An obstacle: the potential is at its maximum (the outside of the grid counts as one too).
    Obstacle,
    /// A goal: the potential is at its minimum.
    Goal,
}

/// A grid of cell states: the Dirichlet problem a harmonic potential is solved on.
///
/// **Invariant**: one state per cell of [`dims`](Self::dims), at least one of them a goal. The
/// outside of the grid is an obstacle.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Grid {
    dims: Dims,
    cells: Vec<CellState>,
    goals: usize,
}

impl Grid {
    /// A grid from one state per cell, in [`Dims::index`] order.
    pub fn new(dims: Dims, cells: Vec<CellState>) -> Result<Self, HarmonicError> {
        if cells.len() != dims.len() {
            return Err(HarmonicError::LengthMismatch {
                expected: dims.len(),
                got: cells.len(),
            });
        }
        let goals = cells.iter().filter(|&&c| c == CellState::Goal).count();
        if goals == 0 {
            return Err(HarmonicError::NoGoal);
        }
        Ok(Self { dims, cells, goals })
    }

    /// A grid from an occupancy map (`true` = obstacle, in [`Dims::index`] order) and goal cells.
    pub fn from_occupancy(
        dims: Dims,
        occupied: &[bool],
        goals: &[Cell],
    ) -> Result<Self, HarmonicError> {
        if occupied.len() != dims.len() {
            return Err(HarmonicError::LengthMismatch {
                expected: dims.len(),
                got: occupied.len(),
            });
        }
        let mut cells: Vec<CellState> = occupied
            .iter()
            .map(|&o| {
                if o {
                    CellState::Obstacle
                } else {
                    CellState::Free
                }
            })
            .collect();
        for &goal in goals {
            let i = dims
                .index(goal)
                .ok_or(HarmonicError::OutOfBounds { cell: goal })?;
            if occupied[i] {
                return Err(HarmonicError::GoalInObstacle { cell: goal });
            }
            cells[i] = CellState::Goal;
        }
        Self::new(dims, cells)
    }

    /// The grid's shape.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// Every cell's state, in [`Dims::index`] order.
    pub fn cells(&self) -> &[CellState] {
        &self.cells
    }

    /// The state of `cell`, if it lies inside the grid.
    pub fn get(&self, cell: Cell) -> Option<CellState> {
        self.dims.index(cell).map(|i| self.cells[i])
    }

    /// Changes one cell (the world changed; solve again, warm-started from the last potential).
    /// Refused when it would remove the last goal.
    pub fn set(&mut self, cell: Cell, state: CellState) -> Result<(), HarmonicError> {
        let i = self
            .dims
            .index(cell)
            .ok_or(HarmonicError::OutOfBounds { cell })?;
        let old = self.cells[i];
        if old == CellState::Goal && state != CellState::Goal && self.goals == 1 {
            return Err(HarmonicError::NoGoal);
        }
        self.goals = self.goals + usize::from(state == CellState::Goal)
            - usize::from(old == CellState::Goal);
        self.cells[i] = state;
        Ok(())
    }

    /// The number of goal cells (at least 1).
    pub fn goal_count(&self) -> usize {
        self.goals
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dimensions_are_checked() {
        assert!(matches!(
            Dims::new_2d(0, 3),
            Err(HarmonicError::EmptyDimension { .. })
        ));
        assert!(matches!(
            Dims::new_3d(1 << 20, 1 << 20, 1 << 20),
            Err(HarmonicError::TooManyCells { .. })
        ));
        assert!(matches!(
            Dims::new_3d(usize::MAX, 2, 1),
            Err(HarmonicError::TooManyCells { .. })
        ));
        let d = Dims::new_3d(3, 4, 5).unwrap();
        assert_eq!(d.len(), 60);
        for i in 0..d.len() {
            assert_eq!(d.index(d.cell(i).unwrap()), Some(i));
        }
        assert_eq!(d.index(Cell::new(3, 0, 0)), None);
        assert_eq!(Dims::new_2d(3, 4).unwrap().index(Cell::new(0, 0, 1)), None);
    }

    #[test]
    fn neighbours_stay_inside_the_grid() {
        let d = Dims::new_3d(3, 4, 5).unwrap();
        let mut corner = vec![];
        d.for_each_neighbour(0, |_, j| corner.push(j));
        corner.sort();
        assert_eq!(corner, vec![1, 3, 12]);
        let centre = d.index(Cell::new(1, 1, 1)).unwrap();
        let mut n = 0;
        d.for_each_neighbour(centre, |_, _| n += 1);
        assert_eq!(n, 6);
        let planar = Dims::new_2d(3, 3).unwrap();
        let mut n = 0;
        planar.for_each_neighbour(4, |_, _| n += 1);
        assert_eq!(n, 4);
    }

    #[test]
    fn grids_are_validated() {
        let d = Dims::new_2d(3, 3).unwrap();
        assert!(matches!(
            Grid::new(d, vec![CellState::Free; 8]),
            Err(HarmonicError::LengthMismatch {
                expected: 9,
                got: 8
            })
        ));
        assert!(matches!(
            Grid::new(d, vec![CellState::Free; 9]),
            Err(HarmonicError::NoGoal)
        ));
        let mut occ = vec![false; 9];
        occ[4] = true;
        assert!(matches!(
            Grid::from_occupancy(d, &occ, &[Cell::xy(1, 1)]),
            Err(HarmonicError::GoalInObstacle { .. })
        ));
        assert!(matches!(
            Grid::from_occupancy(d, &occ, &[Cell::xy(3, 1)]),
            Err(HarmonicError::OutOfBounds { .. })
        ));
        assert!(matches!(
            Grid::from_occupancy(d, &occ, &[]),
            Err(HarmonicError::NoGoal)
        ));
        let mut g = Grid::from_occupancy(d, &occ, &[Cell::xy(0, 0)]).unwrap();
        assert_eq!(g.get(Cell::xy(1, 1)), Some(CellState::Obstacle));
        assert!(matches!(
            g.set(Cell::xy(0, 0), CellState::Free),
            Err(HarmonicError::NoGoal)
        ));
        g.set(Cell::xy(2, 2), CellState::Goal).unwrap();
        g.set(Cell::xy(0, 0), CellState::Free).unwrap();
        assert_eq!(g.goal_count(), 1);
    }
}
