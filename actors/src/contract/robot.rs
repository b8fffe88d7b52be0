//! What a robot service (`cb.robot`) says of itself: its frames, resources, scene, kinematics
//! and planning grids.

use cb_services::harmonic::GridFrame;
use cb_services::world::Occupancy;
use serde::{Deserialize, Serialize};

use super::Scene;

/// What a robot service (`cb.robot`) says of itself: where its frames stream, how many it has
/// published, its clock, and its resources by role.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotInfo {
    /// The key its frames are published on (`<uri>/@frame`).
    pub frame: String,
    /// The key its frames are published on packed (`<uri>/@frame/packed`; see
    /// [`crate::packing`]).
    pub packed: String,
    /// Frames published so far (the last frame's `seq`).
    pub frames: u64,
    pub time: f64,
    pub sensors: Vec<String>,
    pub references: Vec<String>,
    pub effectors: Vec<String>,
    /// What a simulated robot shows of itself and its world, for viewers such as `cb console`;
    /// absent for a robot that has no such picture.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene: Option<Scene>,
    /// Its kinematics, for laws whose potentials need an effector's chain (manipulability);
    /// absent for a robot that does not give them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kinematics: Option<RobotKinematics>,
    /// The occupancy of its world over its position sensors' spaces, for harmonic controllers
    /// with a goal; empty for a robot that gives none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub planning: Vec<RobotPlanning>,
    /// How many times `planning` has changed since the robot started (absent while 0); each
    /// frame carries the same count.
    #[serde(default, skip_serializing_if = "super::is_zero")]
    pub planning_revision: u64,
}

/// A planning grid over the space of some position sensors, with the robot's obstacles on it
/// (inflated by `margin`): cell `(i, j, k)` spans `origin + cell * [i, i+1) x [j, j+1) x [k, k+1)`
/// in the world frame, and `runs` gives the cells in order (`i` fastest, then `j`, then `k`) as
/// run lengths of free and occupied cells alternately, free first. A planar grid (a base's
/// footprint) has `heights`, the slab `[bottom, top]` it stands for, and `dims[2] = 1`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotPlanning {
    /// The position sensors whose space it covers (local names).
    pub sensors: Vec<String>,
    pub origin: [f64; 3],
    pub cell: f64,
    pub dims: [usize; 3],
    pub margin: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heights: Option<[f64; 2]>,
    /// How far from a goal the free cell it is planned to may be (metres).
    pub goal_within: f64,
    pub runs: Vec<u64>,
}

impl RobotPlanning {
    /// The grid of `occupancy` (a volume) for `sensors`.
    pub fn of(sensors: Vec<String>, occupancy: &Occupancy) -> Self {
        let frame = occupancy.frame();
        let mut runs = Vec::new();
        let (mut state, mut run) = (false, 0u64);
        for &o in occupancy.occupied() {
            if o != state {
                runs.push(run);
                (state, run) = (o, 0);
            }
            run += 1;
        }
        runs.push(run);
        Self {
            sensors,
            origin: frame.origin().into(),
            cell: frame.cell_size(),
            dims: frame.dims().shape(),
            margin: occupancy.margin(),
            heights: frame.heights(),
            goal_within: occupancy.goal_within(),
            runs,
        }
    }

    /// The occupancy it describes: refused when the frame is not a valid volume or the runs do
    /// not add up to its cells.
    pub fn occupancy(&self) -> Result<Occupancy, String> {
        let [x, y, _] = self.origin;
        let [nx, ny, nz] = self.dims;
        let frame = match self.heights {
            None => GridFrame::volume(self.origin.into(), self.cell, self.dims),
            Some(_) if nz != 1 => {
                return Err(format!(
                    "planning grid: a planar grid has dims [nx, ny, 1], got {:?}",
                    self.dims
                ));
            }
            Some(heights) => GridFrame::planar([x, y], self.cell, [nx, ny], heights),
        }
        .map_err(|e| format!("planning grid: {e}"))?;
        let cells = frame.dims().len();
        let total = self
            .runs
            .iter()
            .try_fold(0u64, |t, &r| t.checked_add(r))
            .unwrap_or(u64::MAX);
        if total != cells as u64 {
            return Err(format!(
                "planning grid: its runs cover {total} cells, its {:?} grid has {cells}",
                self.dims
            ));
        }
        let mut occupied = Vec::with_capacity(cells);
        for (i, &r) in self.runs.iter().enumerate() {
            occupied.extend(std::iter::repeat_n(i % 2 == 1, r as usize));
        }
        Occupancy::from_cells(frame, self.margin, occupied)
            .and_then(|o| o.with_goal_within(self.goal_within))
            .map_err(|e| format!("planning grid: {e}"))
    }
}

/// A robot's kinematics as its service gives them: its URDF, and the links of the chain each
/// effector drives (in the URDF's own frame: where the robot stands does not change a chain's
/// manipulability).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotKinematics {
    pub urdf: String,
    /// By effector name (a chain effector: a hand's joints branch, and it has none).
    pub chains: std::collections::BTreeMap<String, ChainLinks>,
}

/// The base and tip links of an effector's chain in a URDF.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChainLinks {
    pub base: String,
    pub tip: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planning_grids_round_trip_and_bad_ones_are_refused() {
        use cb_services::math::{Isometry3, Point3, Vector3};
        use cb_services::world::{Body, World, cuboid};
        let mut world = World::new();
        let block = cuboid(Vector3::new(0.1, 0.1, 0.1)).unwrap();
        world
            .add(Body::obstacle("block", block, Isometry3::translation(0.3, 0.3, 0.3)).unwrap())
            .unwrap();
        let volume = GridFrame::volume(Point3::origin(), 0.05, [12, 12, 12]).unwrap();
        let planar = GridFrame::planar([0.0, 0.0], 0.05, [12, 12], [0.0, 0.5]).unwrap();
        for frame in [volume, planar] {
            let o = world
                .occupancy(frame, 0.02)
                .unwrap()
                .with_goal_within(0.3)
                .unwrap();
            assert!(o.occupied_count() > 0);
            let wire = RobotPlanning::of(vec!["hand.position".into()], &o);
            let back: RobotPlanning =
                serde_json::from_value(serde_json::to_value(&wire).unwrap()).unwrap();
            assert_eq!(back.occupancy().unwrap(), o);
        }
        let good = RobotPlanning::of(vec![], &world.occupancy(volume, 0.0).unwrap());
        type Spoil = fn(&mut RobotPlanning);
        let cases: [(Spoil, &str); 5] = [
            (|p| p.runs.push(1), "its runs cover 1729 cells"),
            (
                |p| p.runs = vec![u64::MAX, 2],
                "its runs cover 18446744073709551615 cells",
            ),
            (|p| p.cell = -1.0, "the cell size"),
            (|p| p.dims = [100_000, 100_000, 100_000], "more than"),
            (|p| p.goal_within = -1.0, "the goal's reach"),
        ];
        for (spoil, reason) in cases {
            let mut bad = good.clone();
            spoil(&mut bad);
            let err = bad.occupancy().unwrap_err();
            assert!(err.contains(reason), "{err}");
        }
        let mut flat = RobotPlanning::of(vec![], &world.occupancy(planar, 0.0).unwrap());
        flat.dims[2] = 2;
        assert!(flat.occupancy().unwrap_err().contains("[nx, ny, 1]"));
    }
}
