//! Occupancy of a planning grid from the collision world, and the harmonic field planned on it.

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
/// **Invariant**: one flag per cell of the frame, in [`harmonic::Dims::index`] order; the
/// margin is finite and at least 0.
#[derive(Clone, Debug, PartialEq)]
pub struct Occupancy {
    frame: GridFrame,
    margin: f64,
    occupied: Vec<bool>,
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
