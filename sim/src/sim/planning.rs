//! The planning grids of a robot's position sensors: where each lies (the description's
//! `[[planning]]`, by default a volume over the hands' homes and the placement region) and the
//! world's obstacles rasterized on it, again whenever an obstacle moves.

use std::sync::Arc;

use cb_services::ResourceName;
use cb_services::harmonic;
use cb_services::math::{Isometry3, Point3};
use cb_services::world;

use super::{Sim, SimError, Source};

/// A planning grid's occupancy, the sensors (indices) it serves, and the obstacles' poses it
/// was rasterized from.
#[derive(Clone, Debug)]
pub(super) struct Planned {
    sensors: Vec<usize>,
    occupancy: Arc<world::Occupancy>,
    obstacles: Vec<(ResourceName, Isometry3<f64>)>,
}

impl Sim {
    /// The planning grids of the model's `[[planning]]` (by default one volume covering the
    /// placement region and every position sensor's home) with the world's obstacles on them.
    pub(super) fn plan_grids(&self) -> Result<Vec<Planned>, SimError> {
        let positions: Vec<usize> = (0..self.sensors.len())
            .filter(|&i| matches!(self.sensors[i].source, Source::Position(_)))
            .collect();
        let grids = self.model.planning();
        let named: Vec<&str> = grids
            .iter()
            .flat_map(|g| g.sensors.iter().flatten())
            .map(String::as_str)
            .collect();
        let mut planned = Vec::new();
        for (g, planning) in grids.iter().enumerate() {
            let sensors: Vec<usize> = positions
                .iter()
                .copied()
                .filter(|&i| {
                    let n = self.sensors[i].name.as_str();
                    match &planning.sensors {
                        Some(names) => names.iter().any(|s| s == n),
                        None => !named.contains(&n),
                    }
                })
                .collect();
            if sensors.is_empty() {
                continue;
            }
            let frame = self
                .grid_frame(planning, &sensors)
                .map_err(|e| SimError::Config(format!("planning grid {g}: {e}")))?;
            let bad = |e: world::RasterError| SimError::Config(format!("planning grid {g}: {e}"));
            let mut occupancy = self.world.occupancy(frame, planning.margin).map_err(bad)?;
            if let Some(within) = planning.goal_within {
                occupancy = occupancy.with_goal_within(within).map_err(bad)?;
            }
            planned.push(Planned {
                sensors,
                occupancy: Arc::new(occupancy),
                obstacles: self.obstacle_poses(),
            });
        }
        Ok(planned)
    }

    /// Where a planning grid lies: its box, or the placement region and its sensors' homes
    /// padded; a volume, or a planar grid over the slab.
    fn grid_frame(
        &self,
        planning: &crate::model::Planning,
        sensors: &[usize],
    ) -> Result<harmonic::GridFrame, String> {
        use crate::model::Planning;
        let [min, max] = match planning.bounds {
            Some([min, max]) => [Point3::from(min), Point3::from(max)],
            None => {
                let mut points: Vec<Point3<f64>> = sensors
                    .iter()
                    .filter_map(|&i| match self.sensors[i].source {
                        Source::Position(f) => Some(Point3::from(*self.frames[f].kin.position())),
                        _ => None,
                    })
                    .collect();
                if let Some(p) = self.model.placement(true) {
                    points.push(Point3::new(p.x.0, p.y.0, p.z));
                    points.push(Point3::new(p.x.1, p.y.1, p.z));
                }
                let (mut min, mut max) = (points[0], points[0]);
                for p in &points {
                    min = min.inf(p);
                    max = max.sup(p);
                }
                let pad = cb_services::math::Vector3::repeat(Planning::PAD);
                [min - pad, max + pad]
            }
        };
        let axes = if planning.slab.is_some() { 2 } else { 3 };
        let n: Vec<usize> = (0..axes)
            .map(|a| ((max[a] - min[a]) / planning.cell).ceil().max(1.0) as usize)
            .collect();
        let cells: f64 = n.iter().map(|&v| v as f64).product();
        if cells > Planning::MAX_CELLS as f64 {
            return Err(format!(
                "it would hold {cells} cells of {} m, more than {}: give a larger cell or a \
                 smaller box",
                planning.cell,
                Planning::MAX_CELLS
            ));
        }
        match planning.slab {
            Some(slab) => {
                harmonic::GridFrame::planar([min.x, min.y], planning.cell, [n[0], n[1]], slab)
            }
            None => harmonic::GridFrame::volume(min, planning.cell, [n[0], n[1], n[2]]),
        }
        .map_err(|e| e.to_string())
    }

    fn obstacle_poses(&self) -> Vec<(ResourceName, Isometry3<f64>)> {
        self.world
            .obstacles()
            .map(|b| (b.name().clone(), *b.pose()))
            .collect()
    }

    /// Rasterizes the obstacles again if they moved, were added or were removed since (objects
    /// occupy nothing: a ball placed anew changes nothing).
    pub(super) fn replan_grids(&mut self) {
        self.world_changed = false;
        let obstacles = self.obstacle_poses();
        for planned in &mut self.planning {
            if obstacles == planned.obstacles {
                continue;
            }
            let (frame, margin) = (*planned.occupancy.frame(), planned.occupancy.margin());
            let within = planned.occupancy.goal_within();
            match self
                .world
                .occupancy(frame, margin)
                .and_then(|o| o.with_goal_within(within))
            {
                Ok(occupancy) => {
                    planned.occupancy = Arc::new(occupancy);
                    planned.obstacles = obstacles.clone();
                    self.planning_revision += 1;
                }
                // Only a body added since the grid was made can be one parry cannot measure;
                // the grid then keeps what it had.
                Err(e) => tracing::warn!("a planning grid keeps its old occupancy: {e}"),
            }
        }
    }

    /// The occupancy of the planning grid a position sensor plans on (obstacles inflated by the
    /// grid's margin), the same `Arc` while the obstacles stay where they are; `None` for a
    /// sensor with no grid.
    pub fn occupancy(&self, sensor: &str) -> Option<&Arc<world::Occupancy>> {
        let i = self
            .sensors
            .iter()
            .position(|s| s.name.as_str() == sensor)?;
        self.planning
            .iter()
            .find(|p| p.sensors.contains(&i))
            .map(|p| &p.occupancy)
    }
}
