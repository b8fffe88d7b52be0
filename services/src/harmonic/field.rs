//! A solved potential placed in the world: grid frames and harmonic fields in world coordinates.
//!
//! A [`GridFrame`] says where a grid's cells are: cell `(i, j, k)` spans
//! `origin + cell_size * ([i, i + 1) x [j, j + 1) x [k, k + 1))`. A 3D frame stands for that
//! volume; a 2D (planar) frame stands for the horizontal slab between two heights, each cell the
//! vertical prism over its square — the footprint of a mobile base, which collides at any height
//! of its body. A [`HarmonicField`] couples a solved [`Potential`] with its frame, so that a
//! controller can evaluate `phi` and its gradient at a Cartesian position.

use super::{Cell, CellState, Dims, HarmonicError, Potential};
use crate::math::{DVector, Point3, Vector3};
use crate::potential::Evaluation;

/// Where a grid's cells are in the world (see the module documentation).
///
/// **Invariant**: the cell size is finite and above zero, the origin is finite, and a planar
/// frame's heights are finite with `bottom <= top`. A planar frame has a 2D [`Dims`]; a
/// volume frame a 3D one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridFrame {
    origin: Point3<f64>,
    cell: f64,
    dims: Dims,
    /// The slab a planar frame stands for; `None` for a volume.
    heights: Option<[f64; 2]>,
}

fn finite(name: &'static str, value: f64) -> Result<f64, HarmonicError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(HarmonicError::InvalidSetting { name, value })
    }
}

fn cell_size(cell: f64) -> Result<f64, HarmonicError> {
    if cell > 0.0 && cell.is_finite() {
        Ok(cell)
    } else {
        Err(HarmonicError::InvalidSetting {
            name: "the cell size",
            value: cell,
        })
    }
}

impl GridFrame {
    /// A planar frame: `nx * ny` square cells of side `cell` from the corner `origin = [x, y]`,
    /// standing for the slab `heights = [bottom, top]` (equal heights: a horizontal slice).
    pub fn planar(
        origin: [f64; 2],
        cell: f64,
        [nx, ny]: [usize; 2],
        heights: [f64; 2],
    ) -> Result<Self, HarmonicError> {
        let cell = cell_size(cell)?;
        let dims = Dims::new_2d(nx, ny)?;
        let [x, y] = origin;
        let (x, y) = (finite("the grid origin", x)?, finite("the grid origin", y)?);
        let bottom = finite("the slab's bottom", heights[0])?;
        let top = finite("the slab's top", heights[1])?;
        if top < bottom {
            return Err(HarmonicError::InvalidSetting {
                name: "the slab's top (below its bottom)",
                value: top,
            });
        }
        Ok(Self {
            origin: Point3::new(x, y, bottom),
            cell,
            dims,
            heights: Some([bottom, top]),
        })
    }

    /// A volume frame: `nx * ny * nz` cubic cells of side `cell` from the corner `origin`.
    pub fn volume(
        origin: Point3<f64>,
        cell: f64,
        [nx, ny, nz]: [usize; 3],
    ) -> Result<Self, HarmonicError> {
        let cell = cell_size(cell)?;
        let dims = Dims::new_3d(nx, ny, nz)?;
        for v in origin.iter() {
            finite("the grid origin", *v)?;
        }
        Ok(Self {
            origin,
            cell,
            dims,
            heights: None,
        })
    }

    /// The smallest volume frame of cells of side `cell` from corner `min` that covers the box
    /// up to `max` (at least one cell along each axis; refused if `max` is below `min`).
    pub fn volume_covering(
        min: Point3<f64>,
        max: Point3<f64>,
        cell: f64,
    ) -> Result<Self, HarmonicError> {
        let cell = cell_size(cell)?;
        let mut n = [1usize; 3];
        for a in 0..3 {
            let extent =
                finite("the box's far corner", max[a])? - finite("the grid origin", min[a])?;
            let cells = (extent / cell).ceil();
            if !(cells >= 0.0 && cells <= super::MAX_CELLS as f64) {
                return Err(HarmonicError::InvalidSetting {
                    name: "the box's extent in cells",
                    value: cells,
                });
            }
            n[a] = (cells as usize).max(1);
        }
        Self::volume(min, cell, n)
    }

    /// The corner of cell `(0, 0, 0)` (for a planar frame, `z` is the slab's bottom).
    pub fn origin(&self) -> Point3<f64> {
        self.origin
    }

    /// The side of a cell (metres).
    pub fn cell_size(&self) -> f64 {
        self.cell
    }

    /// The grid's shape.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// `[bottom, top]` of a planar frame's slab; `None` for a volume.
    pub fn heights(&self) -> Option<[f64; 2]> {
        self.heights
    }

    /// Half the diagonal of a cell in the grid's own dimensions: `cell * sqrt(rank) / 2`. Every
    /// point of a cell (of its prism, in 2D) is at most this far from its centre (from the
    /// vertical segment through its centre, in 2D).
    pub fn half_diagonal(&self) -> f64 {
        0.5 * self.cell * (self.dims.rank() as f64).sqrt()
    }

    /// The continuous grid coordinates of a world point, in cell units (`z = 0` in 2D: a planar
    /// frame ignores heights). Not checked against the grid's extent.
    pub fn to_grid(&self, point: &Point3<f64>) -> Point3<f64> {
        let mut g = (point - self.origin) / self.cell;
        if self.dims.rank() == 2 {
            g.z = 0.0;
        }
        Point3::from(g)
    }

    /// The cell containing a world point (in 2D whatever its height), if the grid has one there.
    pub fn cell_of(&self, point: &Point3<f64>) -> Option<Cell> {
        let g = self.to_grid(point);
        let shape = self.dims.shape();
        let mut c = [0usize; 3];
        for a in 0..self.dims.rank() {
            // Also false for NaN.
            if !(g[a] >= 0.0 && g[a] < shape[a] as f64) {
                return None;
            }
            c[a] = g[a] as usize;
        }
        let cell = Cell::new(c[0], c[1], c[2]);
        self.dims.contains(cell).then_some(cell)
    }

    /// The world position of a cell's centre (in 2D at the middle of the slab).
    pub fn centre(&self, cell: Cell) -> Option<Point3<f64>> {
        if !self.dims.contains(cell) {
            return None;
        }
        let [i, j, k] = cell.coords();
        let mut p =
            self.origin + Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * self.cell;
        if let Some([bottom, top]) = self.heights {
            p.z = 0.5 * (bottom + top);
        }
        Some(p)
    }
}

/// A harmonic potential in world coordinates: a solved [`Potential`] on the grid of a
/// [`GridFrame`], evaluated at Cartesian positions.
///
/// # Values and gradients
/// `phi` at a point is the multilinear interpolation of the cell-centre values of the
/// potential (log form, `-ln(1 - u)`) between the `2^rank` centres around it, and the gradient
/// is the exact derivative of that interpolation, per metre. A piecewise multilinear
/// interpolation of a potential whose every free cell has a strictly lower neighbour has no local
/// minimum but the goals (along every grid line it is linear), so descending it reaches a goal.
/// Where one of those centres has no finite value (within half a cell of an obstacle, of a region
/// cut off from the goals, or of the grid's edge), `phi` is interpolated over the centres that
/// have one (their weights renormalized; continuous with the full interpolation) and the
/// gradient is the potential's upwind gradient interpolated the same way
/// ([`Potential::gradient_at`]): still a descent direction, pointing away from the obstacle,
/// though not the exact derivative of `phi` there. In 2D, heights are ignored and the gradient's
/// `z` is 0.
///
/// # Where there is no field
/// [`evaluate`](Self::evaluate) refuses a point outside the grid, in an occupied cell or in a cell
/// cut off from every goal, with an error that says which. It never returns NaN or infinity:
/// where it answers, `phi` is finite.
///
/// # The step the controller takes
/// The log-form gradient has about the same magnitude anywhere far from the goal (the potential
/// grows about linearly along the path), so its size says little about how far to go. The
/// controller therefore descends along the gradient's direction only, by
/// [`descent`](Self::descent): `min(step, phi / |grad|)` metres along `-grad / |grad|`, per unit
/// gain — at most [`step`](Self::step) (one cell by default), and near the goal the Newton step
/// that would bring `phi` to 0 to first order, so it slows down and comes to rest on the goal
/// instead of circling it.
///
/// **Invariant**: the frame's dims are the potential's grid's; `step` is finite and above zero.
#[derive(Clone, Debug)]
pub struct HarmonicField {
    frame: GridFrame,
    potential: Potential,
    step: f64,
}

impl HarmonicField {
    /// The potential placed by `frame`, whose dims must be its grid's. The step is one cell.
    pub fn new(frame: GridFrame, potential: Potential) -> Result<Self, HarmonicError> {
        let grid = potential.grid().dims();
        if grid != frame.dims() {
            return Err(HarmonicError::FrameMismatch {
                frame: frame.dims().shape(),
                frame_rank: frame.dims().rank(),
                grid: grid.shape(),
                grid_rank: grid.rank(),
            });
        }
        Ok(Self {
            step: frame.cell_size(),
            frame,
            potential,
        })
    }

    /// The same field with another step length (metres per unit gain, finite and above zero).
    pub fn with_step(mut self, step: f64) -> Result<Self, HarmonicError> {
        if !(step > 0.0 && step.is_finite()) {
            return Err(HarmonicError::InvalidSetting {
                name: "the step length",
                value: step,
            });
        }
        self.step = step;
        Ok(self)
    }

    pub fn frame(&self) -> &GridFrame {
        &self.frame
    }

    pub fn potential(&self) -> &Potential {
        &self.potential
    }

    /// The longest displacement the controller asks for per unit gain (metres).
    pub fn step(&self) -> f64 {
        self.step
    }

    /// `phi` and its gradient (per metre, world frame) at a world point (see the type's
    /// documentation for where it is refused).
    pub fn evaluate(&self, point: &Point3<f64>) -> Result<Evaluation, HarmonicError> {
        let (phi, gradient) = self.interpolate(point)?;
        Ok(Evaluation {
            phi,
            gradient: DVector::from_column_slice(gradient.as_slice()),
        })
    }

    /// `phi` and its gradient: the exact derivative of `phi` when every surrounding centre has a
    /// value, else the interpolated upwind gradient.
    fn interpolate(&self, point: &Point3<f64>) -> Result<(f64, Vector3<f64>), HarmonicError> {
        let outside = || HarmonicError::PointOutside {
            point: [point.x, point.y, point.z],
        };
        let cell = self.frame.cell_of(point).ok_or_else(outside)?;
        let dims = self.frame.dims();
        let rank = dims.rank();
        let shape = dims.shape();
        match self.potential.grid().get(cell) {
            Some(CellState::Obstacle) => return Err(HarmonicError::InObstacle { cell }),
            Some(_) => {}
            None => return Err(outside()),
        }
        if !self.potential.value(cell).is_some_and(f64::is_finite) {
            return Err(HarmonicError::Unreachable { cell });
        }
        let g = self.frame.to_grid(point);
        let (base, t) = super::potential::corners(&g, rank);
        let values = self.potential.values();
        let mut phi = 0.0;
        let mut weight = 0.0;
        let mut d = Vector3::zeros();
        let mut complete = true;
        for corner in 0..(1usize << rank) {
            let mut c = [0usize; 3];
            let mut value = None;
            let mut inside = true;
            for a in 0..rank {
                let ca = base[a] + ((corner >> a) & 1) as isize;
                if ca < 0 || ca as usize >= shape[a] {
                    inside = false;
                    break;
                }
                c[a] = ca as usize;
            }
            if inside {
                value = dims
                    .index(Cell::new(c[0], c[1], c[2]))
                    .map(|i| values[i])
                    .filter(|v| v.is_finite());
            }
            let w: f64 = (0..rank)
                .map(|a| {
                    if (corner >> a) & 1 == 1 {
                        t[a]
                    } else {
                        1.0 - t[a]
                    }
                })
                .product();
            let Some(v) = value else {
                complete = false;
                continue;
            };
            phi += w * v;
            weight += w;
            for a in 0..rank {
                let dw: f64 = (0..rank)
                    .map(|b| match (b == a, (corner >> b) & 1 == 1) {
                        (true, true) => 1.0,
                        (true, false) => -1.0,
                        (false, true) => t[b],
                        (false, false) => 1.0 - t[b],
                    })
                    .product();
                d[a] += dw * v;
            }
        }
        // The containing cell's centre is a corner of weight at least 2^-rank, so weight > 0.
        let phi = phi / weight;
        let gradient = if complete {
            d / self.frame.cell_size()
        } else {
            self.potential.gradient_at(&g)? / self.frame.cell_size()
        };
        Ok((phi, gradient))
    }

    /// The vector a controller descends along (see the type's documentation): `grad` scaled to
    /// length `min(step, phi / |grad|)`, zero where the gradient vanishes. Finite for any finite
    /// evaluation.
    pub fn descent(&self, evaluation: &Evaluation) -> DVector<f64> {
        let g = &evaluation.gradient;
        let norm = g.norm();
        if !(norm > 0.0 && norm.is_finite() && evaluation.phi.is_finite()) {
            return DVector::zeros(g.len());
        }
        let length = self.step.min(evaluation.phi.max(0.0) / norm);
        g * (length / norm)
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::harmonic::{Grid, SolverConfig, solve};

    /// A 2D field: 24 x 20 cells of 0.1 m from (-1.2, 0.3), a wall from x = 8 to 10 with a gap at
    /// the top, the goal at cell (20, 4).
    fn planar_field() -> &'static HarmonicField {
        static FIELD: std::sync::OnceLock<HarmonicField> = std::sync::OnceLock::new();
        FIELD.get_or_init(solve_planar)
    }

    fn volume_field() -> &'static HarmonicField {
        static FIELD: std::sync::OnceLock<HarmonicField> = std::sync::OnceLock::new();
        FIELD.get_or_init(solve_volume)
    }

    fn solve_planar() -> HarmonicField {
        let dims = Dims::new_2d(24, 20).unwrap();
        let mut occupied = vec![false; dims.len()];
        for y in 0..15 {
            for x in 8..=10 {
                occupied[dims.index(Cell::xy(x, y)).unwrap()] = true;
            }
        }
        let grid = Grid::from_occupancy(dims, &occupied, &[Cell::xy(20, 4)]).unwrap();
        let potential = solve(&grid, &SolverConfig::default(), None).unwrap();
        let frame = GridFrame::planar([-1.2, 0.3], 0.1, [24, 20], [0.0, 0.5]).unwrap();
        HarmonicField::new(frame, potential).unwrap()
    }

    /// A 3D field: 10^3 cells of 0.05 m from (0.2, -0.25, 0), a block in the middle, goal at
    /// (8, 5, 5).
    fn solve_volume() -> HarmonicField {
        let dims = Dims::new_3d(10, 10, 10).unwrap();
        let mut occupied = vec![false; dims.len()];
        for z in 2..8 {
            for y in 2..8 {
                for x in 4..6 {
                    occupied[dims.index(Cell::new(x, y, z)).unwrap()] = true;
                }
            }
        }
        let grid = Grid::from_occupancy(dims, &occupied, &[Cell::new(8, 5, 5)]).unwrap();
        let potential = solve(&grid, &SolverConfig::default(), None).unwrap();
        let frame = GridFrame::volume(Point3::new(0.2, -0.25, 0.0), 0.05, [10, 10, 10]).unwrap();
        HarmonicField::new(frame, potential).unwrap()
    }

    /// Whether every centre around `p` has a finite value and `p` is at least `gap` (in cells)
    /// from the grid lines through the centres, where the interpolation has kinks.
    fn interior(field: &HarmonicField, p: &Point3<f64>, gap: f64) -> bool {
        let g = field.frame().to_grid(p);
        let rank = field.frame().dims().rank();
        let mut base = [0i64; 3];
        for a in 0..rank {
            let q = g[a] - 0.5;
            if (q - q.round()).abs() < gap {
                return false;
            }
            base[a] = q.floor() as i64;
        }
        (0..1usize << rank).all(|corner| {
            let mut c = [0usize; 3];
            for a in 0..rank {
                let v = base[a] + ((corner >> a) & 1) as i64;
                if v < 0 {
                    return false;
                }
                c[a] = v as usize;
            }
            field
                .potential()
                .value(Cell::new(c[0], c[1], c[2]))
                .is_some_and(f64::is_finite)
        })
    }

    fn fd_check(field: &HarmonicField, p: &Point3<f64>) -> Result<(), TestCaseError> {
        let e = field.evaluate(p).unwrap();
        prop_assert!(e.phi.is_finite() && e.gradient.iter().all(|v| v.is_finite()));
        let h = 1e-6;
        for a in 0..field.frame().dims().rank() {
            let mut plus = *p;
            plus[a] += h;
            let mut minus = *p;
            minus[a] -= h;
            let fd = (field.evaluate(&plus).unwrap().phi - field.evaluate(&minus).unwrap().phi)
                / (2.0 * h);
            prop_assert!(
                (e.gradient[a] - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                "axis {}: {} vs {}",
                a,
                e.gradient[a],
                fd
            );
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(crate::test_config(256))]

        /// Issue 5: in free space the field's gradient is the derivative of its `phi`.
        #[test]
        fn planar_gradient_matches_finite_differences(x in -1.2f64..1.2, y in 0.3f64..2.3) {
            let field = planar_field();
            let p = Point3::new(x, y, 0.25);
            prop_assume!(interior(field, &p, 1e-3));
            fd_check(field, &p)?;
            prop_assert_eq!(field.evaluate(&p).unwrap().gradient[2], 0.0);
        }

        #[test]
        fn volume_gradient_matches_finite_differences(
            x in 0.2f64..0.7, y in -0.25f64..0.25, z in 0.0f64..0.5,
        ) {
            let field = volume_field();
            let p = Point3::new(x, y, z);
            prop_assume!(interior(field, &p, 1e-3));
            fd_check(field, &p)?;
        }

        /// Everywhere: a finite answer in free cells connected to the goal, a refusal that says
        /// why elsewhere, and a finite descent vector no longer than the step.
        #[test]
        fn evaluation_is_finite_or_refused(x in -1.3f64..1.3, y in 0.2f64..2.4, z in -1.0f64..1.0) {
            let field = planar_field();
            let p = Point3::new(x, y, z);
            match (field.frame().cell_of(&p), field.evaluate(&p)) {
                (None, Err(HarmonicError::PointOutside { .. })) => {}
                (Some(cell), Err(HarmonicError::InObstacle { cell: c })) => {
                    prop_assert_eq!(cell, c);
                    prop_assert_eq!(field.potential().grid().get(cell), Some(CellState::Obstacle));
                }
                (Some(_), Ok(e)) => {
                    prop_assert!(e.phi.is_finite() && e.phi >= 0.0);
                    prop_assert!(e.gradient.iter().all(|v| v.is_finite()));
                    let d = field.descent(&e);
                    prop_assert!(d.iter().all(|v| v.is_finite()));
                    prop_assert!(d.norm() <= field.step() * (1.0 + 1e-12));
                    // Along the gradient: the controller moves down it.
                    prop_assert!(d.dot(&e.gradient) >= 0.0);
                }
                (cell, other) => prop_assert!(false, "{:?} gave {:?}", cell, other),
            }
        }
    }

    #[test]
    fn frames_map_points_to_cells_and_back() {
        let frame = GridFrame::volume(Point3::new(0.2, -0.25, 0.0), 0.05, [10, 10, 10]).unwrap();
        let cell = Cell::new(3, 7, 0);
        let centre = frame.centre(cell).unwrap();
        assert!((centre - Point3::new(0.375, 0.125, 0.025)).norm() < 1e-12);
        assert_eq!(frame.cell_of(&centre), Some(cell));
        assert_eq!(
            frame.cell_of(&Point3::new(0.2, -0.25, 0.0)),
            Some(Cell::new(0, 0, 0))
        );
        assert_eq!(frame.cell_of(&Point3::new(0.71, 0.0, 0.0)), None);
        assert_eq!(frame.cell_of(&Point3::new(0.3, 0.0, -1e-9)), None);
        assert_eq!(frame.centre(Cell::new(10, 0, 0)), None);
        assert!((frame.half_diagonal() - 0.025 * 3f64.sqrt()).abs() < 1e-15);
        let planar = GridFrame::planar([0.0, 0.0], 0.5, [4, 2], [0.1, 0.3]).unwrap();
        assert_eq!(
            planar.cell_of(&Point3::new(1.9, 0.6, -5.0)),
            Some(Cell::xy(3, 1))
        );
        assert_eq!(
            planar.centre(Cell::xy(0, 0)),
            Some(Point3::new(0.25, 0.25, 0.2))
        );
        let covering =
            GridFrame::volume_covering(Point3::origin(), Point3::new(1.0, 0.45, 0.01), 0.1)
                .unwrap();
        assert_eq!(covering.dims().shape(), [10, 5, 1]);
        assert!(
            GridFrame::volume_covering(Point3::origin(), Point3::new(1.0, -0.1, 1.0), 0.1).is_err()
        );
    }

    #[test]
    fn fields_check_their_frame_and_step() {
        let field = volume_field();
        let potential = field.potential().clone();
        let wrong = GridFrame::volume(Point3::origin(), 0.05, [10, 10, 9]).unwrap();
        assert!(matches!(
            HarmonicField::new(wrong, potential.clone()),
            Err(HarmonicError::FrameMismatch { .. })
        ));
        let planar = GridFrame::planar([0.0, 0.0], 0.05, [10, 10], [0.0, 0.0]).unwrap();
        assert!(HarmonicField::new(planar, potential).is_err());
        assert_eq!(field.step(), 0.05);
        for bad in [0.0, -1.0, f64::NAN] {
            assert!(field.clone().with_step(bad).is_err());
        }
        assert_eq!(field.clone().with_step(0.2).unwrap().step(), 0.2);
        // At the goal's centre the field is 0 and the descent vanishes; next to it the descent
        // is the Newton step toward 0, shorter than the step.
        let goal = field.frame().centre(Cell::new(8, 5, 5)).unwrap();
        let at_goal = field.evaluate(&goal).unwrap();
        assert_eq!(at_goal.phi, 0.0);
        assert!(field.descent(&at_goal).iter().all(|&v| v == 0.0));
        let near = field
            .evaluate(&(goal + Vector3::new(0.004, 0.0, 0.0)))
            .unwrap();
        let d = field.descent(&near);
        assert!(d.norm() < field.step() && d.norm() > 0.0, "{d}");
        assert!(d[0] > 0.0, "{d}");
        let nan = Evaluation {
            phi: f64::NAN,
            gradient: DVector::from_element(3, 1.0),
        };
        assert_eq!(field.descent(&nan), DVector::zeros(3));
        // Inside the block and cut off from nothing: refused with the cell.
        let inside = field.frame().centre(Cell::new(4, 5, 5)).unwrap();
        assert_eq!(
            field.evaluate(&inside).unwrap_err(),
            HarmonicError::InObstacle {
                cell: Cell::new(4, 5, 5)
            }
        );
    }
}
