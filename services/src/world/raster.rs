//! Occupancy of a planning grid from the collision world, and the harmonic field planned on it.

use std::collections::VecDeque;
use std::sync::Arc;

use parry3d_f64::bounding_volume::BoundingVolume;
use parry3d_f64::query;
use parry3d_f64::shape::Segment;

use super::World;
use crate::harmonic::{self, Cell, Grid, GridFrame, HarmonicError, HarmonicField, SolverConfig};
use crate::math::{Isometry3, Point3};
use crate::resource::ResourceName;

/// Why a grid could not be rasterized or planned on.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RasterError {
    /// A bad frame (cell size, empty grid), a bad solver setting or a failed solve.
    #[error(transparent)]
    Harmonic(#[from] HarmonicError),
    #[error("the inflation margin must be a finite number at least 0, got {0}")]
    Margin(f64),
    #[error("goal {point:?} is outside the grid")]
    GoalOutside { point: [f64; 3] },
    #[error("goal {point:?} is in cell {cell}, inside an obstacle inflated by {margin} m")]
    GoalInObstacle {
        point: [f64; 3],
        cell: Cell,
        margin: f64,
    },
    #[error("a plan needs at least one goal")]
    NoGoal,
    #[error("parry cannot measure the distance to the shape of `{0}`")]
    Unsupported(ResourceName),
}

/// Which cells of a [`GridFrame`] the world's obstacles, inflated by a margin, occupy.
///
/// # The rule
/// A cell is occupied when the distance from its centre to some obstacle is below
/// `margin + half_diagonal`, with `half_diagonal = cell * sqrt(rank) / 2`
/// ([`GridFrame::half_diagonal`]). In 2D the "centre" is the vertical segment through the cell's
/// centre across the frame's slab (a point for a slice), and the distance is to that segment:
/// the footprint of a base collides at any height of its body.
///
/// Every point of a cell is within `half_diagonal` of its centre, so by the triangle inequality
/// **every point of a free cell is at least `margin` from every obstacle**: a robot of radius
/// `margin` whose reference point stays in free cells never touches an obstacle. The price is
/// conservatism: a cell whose centre is up to `margin + half_diagonal` from an obstacle is
/// occupied though part of it is clear. Distances come from parry's point projection (3D) and
/// shape distance (2D) queries, after a cull by each obstacle's bounding box loosened by the same
/// amount. Objects ([`super::BodyKind::Object`]) occupy nothing: they are what a plan reaches.
///
/// A goal in an occupied cell (a ball on a table) is planned to the nearest free cell within
/// [`goal_within`](Occupancy::goal_within) of it ([`Occupancy::goal_near`]).
///
/// **Invariant**: one flag per cell of the frame, in [`harmonic::Dims::index`] order; the
/// margin and `goal_within` are finite and at least 0.
#[derive(Clone, Debug, PartialEq)]
pub struct Occupancy {
    frame: GridFrame,
    margin: f64,
    occupied: Vec<bool>,
    goal_within: f64,
}

impl World {
    /// Rasterizes the obstacles onto `frame`, inflated by `margin` (see [`Occupancy`]).
    pub fn occupancy(&self, frame: GridFrame, margin: f64) -> Result<Occupancy, RasterError> {
        if !(margin >= 0.0 && margin.is_finite()) {
            return Err(RasterError::Margin(margin));
        }
        let dims = frame.dims();
        let [nx, ny, nz] = dims.shape();
        let cell = frame.cell_size();
        let origin = frame.origin();
        let reach = margin + frame.half_diagonal();
        let mut occupied = vec![false; dims.len()];
        for body in self.obstacles() {
            let aabb = body.shape.compute_aabb(&body.pose).loosened(reach);
            // Index ranges of the centres inside the loosened box (conservative; the exact test
            // follows). `as isize` saturates, so unbounded shapes (half-spaces) clamp too.
            let range = |a: usize, n: usize| {
                let lo = ((aabb.mins[a] - origin[a]) / cell - 0.5).floor();
                let hi = ((aabb.maxs[a] - origin[a]) / cell - 0.5).ceil();
                let lo = (lo as isize).max(0) as usize;
                let hi = (hi as isize).min(n as isize - 1);
                (hi >= lo as isize).then_some(lo..=hi as usize)
            };
            let (Some(xs), Some(ys)) = (range(0, nx), range(1, ny)) else {
                continue;
            };
            let zs = match frame.heights() {
                Some([bottom, top]) if top < aabb.mins.z || bottom > aabb.maxs.z => continue,
                Some(_) => 0..=0,
                None => match range(2, nz) {
                    Some(zs) => zs,
                    None => continue,
                },
            };
            for z in zs {
                for y in ys.clone() {
                    for x in xs.clone() {
                        let c = Cell::new(x, y, z);
                        let Some(i) = dims.index(c) else { continue };
                        if occupied[i] {
                            continue;
                        }
                        let Some(centre) = frame.centre(c) else {
                            continue;
                        };
                        let d = match frame.heights() {
                            Some([bottom, top]) if top > bottom => {
                                let column = Segment::new(
                                    Point3::new(centre.x, centre.y, bottom),
                                    Point3::new(centre.x, centre.y, top),
                                );
                                query::distance(
                                    &Isometry3::identity(),
                                    &column,
                                    &body.pose,
                                    body.shape.as_ref(),
                                )
                                .map_err(|_| RasterError::Unsupported(body.name.clone()))?
                            }
                            _ => body.distance_to_point(&centre),
                        };
                        occupied[i] = d < reach;
                    }
                }
            }
        }
        Ok(Occupancy {
            goal_within: margin + 2.0 * frame.half_diagonal(),
            frame,
            margin,
            occupied,
        })
    }
}

impl Occupancy {
    pub fn frame(&self) -> &GridFrame {
        &self.frame
    }

    /// The inflation margin (metres).
    pub fn margin(&self) -> f64 {
        self.margin
    }

    /// One flag per cell, `true` = occupied, in [`harmonic::Dims::index`] order.
    pub fn occupied(&self) -> &[bool] {
        &self.occupied
    }

    /// Whether `cell` is occupied, if it lies in the grid.
    pub fn is_occupied(&self, cell: Cell) -> Option<bool> {
        self.frame.dims().index(cell).map(|i| self.occupied[i])
    }

    /// The number of occupied cells.
    pub fn occupied_count(&self) -> usize {
        self.occupied.iter().filter(|&&o| o).count()
    }

    /// The cell of a goal point (in 2D whatever its height): refused outside the grid or in an
    /// occupied cell.
    pub fn goal_cell(&self, point: &Point3<f64>) -> Result<Cell, RasterError> {
        let p = [point.x, point.y, point.z];
        let cell = self
            .frame
            .cell_of(point)
            .ok_or(RasterError::GoalOutside { point: p })?;
        if self.is_occupied(cell) == Some(true) {
            return Err(RasterError::GoalInObstacle {
                point: p,
                cell,
                margin: self.margin,
            });
        }
        Ok(cell)
    }

    /// The Dirichlet problem with these goal points.
    pub fn grid(&self, goals: &[Point3<f64>]) -> Result<Grid, RasterError> {
        if goals.is_empty() {
            return Err(RasterError::NoGoal);
        }
        let cells = goals
            .iter()
            .map(|g| self.goal_cell(g))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Grid::from_occupancy(
            self.frame.dims(),
            &self.occupied,
            &cells,
        )?)
    }

    /// Solves the harmonic potential toward these goal points and places it in the world.
    pub fn plan(
        &self,
        goals: &[Point3<f64>],
        config: &SolverConfig,
    ) -> Result<HarmonicField, RasterError> {
        let grid = self.grid(goals)?;
        let potential = harmonic::solve(&grid, config, None)?;
        Ok(HarmonicField::new(self.frame, potential)?)
    }
}

impl Occupancy {
    /// An occupancy given cell by cell (one flag per cell of `frame`, in [`harmonic::Dims::index`]
    /// order), as a robot's service sends it: refused when the count is not the frame's or the
    /// margin is not a finite number at least 0.
    pub fn from_cells(
        frame: GridFrame,
        margin: f64,
        occupied: Vec<bool>,
    ) -> Result<Self, RasterError> {
        if !(margin >= 0.0 && margin.is_finite()) {
            return Err(RasterError::Margin(margin));
        }
        if occupied.len() != frame.dims().len() {
            return Err(HarmonicError::LengthMismatch {
                expected: frame.dims().len(),
                got: occupied.len(),
            }
            .into());
        }
        Ok(Self {
            goal_within: margin + 2.0 * frame.half_diagonal(),
            frame,
            margin,
            occupied,
        })
    }

    /// How far from a goal point the centre of the free cell it is planned to may be: by
    /// default `margin + 2 * half_diagonal`, enough for an object resting on an obstacle (its
    /// cell within the margin); a base that stops beside a table, arm's length from the object
    /// on it, plans with more. Refused unless finite and at least 0.
    pub fn with_goal_within(mut self, distance: f64) -> Result<Self, RasterError> {
        if !(distance >= 0.0 && distance.is_finite()) {
            return Err(HarmonicError::InvalidSetting {
                name: "the goal's reach to a free cell",
                value: distance,
            }
            .into());
        }
        self.goal_within = distance;
        Ok(self)
    }

    /// See [`with_goal_within`](Self::with_goal_within).
    pub fn goal_within(&self) -> f64 {
        self.goal_within
    }

    /// The free cell a goal at `point` is planned to: its own cell, or when that is occupied
    /// (an object resting on a table lies within the table's inflated margin) the free cell
    /// nearest the point whose centre is within [`goal_within`](Self::goal_within) of it (ties
    /// by cell order). Refused outside the grid, or with no free cell that near.
    pub fn goal_near(&self, point: &Point3<f64>) -> Result<Cell, RasterError> {
        let own = match self.goal_cell(point) {
            Err(RasterError::GoalInObstacle { cell, .. }) => cell,
            free_or_outside => return free_or_outside,
        };
        let reach = self.goal_within;
        let cells = (reach / self.frame.cell_size()).ceil() as usize;
        let [nx, ny, nz] = self.frame.dims().shape();
        let [x, y, z] = own.coords();
        let span =
            |c: usize, n: usize| c.saturating_sub(cells)..=c.saturating_add(cells).min(n - 1);
        let mut best: Option<(f64, Cell)> = None;
        for k in span(z, nz) {
            for j in span(y, ny) {
                for i in span(x, nx) {
                    let c = Cell::new(i, j, k);
                    if self.is_occupied(c) != Some(false) {
                        continue;
                    }
                    let Some(centre) = self.frame.centre(c) else {
                        continue;
                    };
                    let mut offset = centre - point;
                    if self.frame.heights().is_some() {
                        offset.z = 0.0;
                    }
                    let d = offset.norm();
                    if d <= reach && best.is_none_or(|(b, _)| d < b) {
                        best = Some((d, c));
                    }
                }
            }
        }
        best.map(|(_, c)| c).ok_or(RasterError::GoalInObstacle {
            point: [point.x, point.y, point.z],
            cell: own,
            margin: self.margin,
        })
    }
}

/// A harmonic field toward a moving goal over an occupancy, kept between cycles: planned when
/// first asked, planned again only when the occupancy changes or the goal has moved more than a
/// cell from where the plan was made for and into another cell ([`Occupancy::goal_near`]),
/// from the last plan's potential (a warm start: [`harmonic::solve`]). A controller whose goal
/// is a sensed position (a ball triangulated by a stereo head, jittering by a centimetre or
/// so) holds one: the hysteresis keeps the jitter from flipping the plan between two cells.
///
/// It keeps its last two plans, the newest first, and takes any of them that fits:
/// a goal whose estimate swings between two cells (uBot-5's, as it drives, flipped at every
/// plan: 451 plans in one seed of FETCH) is planned once for each.
#[derive(Clone, Debug)]
pub struct FieldPlanner {
    config: SolverConfig,
    recent: VecDeque<Planned>,
    plans: u64,
}

/// The plans a [`FieldPlanner`] keeps.
const KEPT_PLANS: usize = 2;

#[derive(Clone, Debug)]
struct Planned {
    occupancy: Arc<Occupancy>,
    /// The goal point the plan was made for, and its cell.
    at: Point3<f64>,
    goal: Cell,
    field: Arc<HarmonicField>,
}

impl Default for FieldPlanner {
    fn default() -> Self {
        Self::new(SolverConfig::default())
    }
}

impl FieldPlanner {
    pub fn new(config: SolverConfig) -> Self {
        Self {
            config,
            recent: VecDeque::with_capacity(KEPT_PLANS),
            plans: 0,
        }
    }

    /// The field toward `goal` over `occupancy`: a kept one if the occupancy is the same and
    /// the goal is within a cell of where that plan was made for or in the same cell, else a
    /// new plan, warm-started from the newest. A refused goal (outside the grid, with no free
    /// cell near it) or a failed solve leaves the plans as they were.
    pub fn field(
        &mut self,
        occupancy: &Arc<Occupancy>,
        goal: &Point3<f64>,
    ) -> Result<&Arc<HarmonicField>, RasterError> {
        let same_world =
            |p: &Planned| Arc::ptr_eq(&p.occupancy, occupancy) || *p.occupancy == **occupancy;
        let offset = |p: &Planned| {
            let mut d = goal - p.at;
            if occupancy.frame.heights().is_some() {
                d.z = 0.0;
            }
            d.norm()
        };
        let near = self
            .recent
            .iter()
            .position(|p| same_world(p) && offset(p) <= occupancy.frame.cell_size());
        let found = match near {
            Some(k) => Some(k),
            None => {
                let cell = occupancy.goal_near(goal)?;
                let same = self
                    .recent
                    .iter()
                    .position(|p| p.goal == cell && same_world(p));
                if same.is_none() {
                    self.plan(occupancy, goal, cell)?;
                }
                same
            }
        };
        if let Some(k) = found {
            // The plan taken is the newest: the next warm start, and the first looked at.
            let taken = self.recent.remove(k).expect("found among the kept plans");
            self.recent.push_front(taken);
        }
        Ok(&self.recent.front().expect("planned or found above").field)
    }

    /// A new plan toward `cell`, warm-started from the newest kept one, kept as the newest.
    fn plan(
        &mut self,
        occupancy: &Arc<Occupancy>,
        goal: &Point3<f64>,
        cell: Cell,
    ) -> Result<(), RasterError> {
        let grid = Grid::from_occupancy(occupancy.frame.dims(), &occupancy.occupied, &[cell])?;
        let warm = self
            .recent
            .front()
            .map(|p| p.field.potential())
            .filter(|p| p.grid().dims() == grid.dims());
        let potential = harmonic::solve(&grid, &self.config, warm)?;
        let field = HarmonicField::new(occupancy.frame, potential)?;
        self.plans += 1;
        self.recent.truncate(KEPT_PLANS - 1);
        self.recent.push_front(Planned {
            occupancy: Arc::clone(occupancy),
            at: *goal,
            goal: cell,
            field: Arc::new(field),
        });
        Ok(())
    }

    /// How many plans it has made.
    pub fn plans(&self) -> u64 {
        self.plans
    }
}
