//! The robot's [`Scene`]: a picture of it in its world for viewers such as `cb console`.

use cb_actors::contract::{Scene, SceneBody, SceneCamera, SceneLink, SceneSolid};
use cb_services::world;

use super::{Sim, Source};

impl Sim {
    /// The robot in its world now, for viewers: each frame's chain, the world's bodies, each
    /// camera's heading, the solid parts.
    pub(super) fn picture(&self) -> Scene {
        let point = |v: &cb_services::math::Vector3<f64>| [v.x, v.y, v.z];
        let links = self
            .frames
            .iter()
            .map(|f| {
                let mut points = vec![point(&self.model.mount().translation.vector)];
                points.extend(f.kin.joint_origins().iter().map(point));
                points.push(point(f.kin.position()));
                SceneLink {
                    name: f.chain.tip().to_string(),
                    points,
                }
            })
            .collect();
        let bodies = self
            .world
            .bodies()
            .iter()
            .map(|b| {
                let aabb = b.shape().compute_aabb(b.pose());
                let centre = b.pose().translation.vector;
                SceneBody {
                    name: b.name().to_string(),
                    kind: match b.kind() {
                        world::BodyKind::Obstacle => "obstacle",
                        world::BodyKind::Object => "object",
                        _ => "other",
                    }
                    .to_string(),
                    centre: point(&centre),
                    min: point(&aabb.mins.coords),
                    max: point(&aabb.maxs.coords),
                    radius: b.shape().as_ball().map(|ball| ball.radius),
                    colour: b.colour().components(),
                }
            })
            .collect();
        let cameras = self
            .sensors
            .iter()
            .zip(&self.readings)
            .filter_map(|(s, reading)| match s.source {
                Source::Camera { frame, .. } => Some(SceneCamera {
                    name: s.name.to_string(),
                    position: point(self.frames[frame].kin.position()),
                    heading: reading
                        .value
                        .as_ref()
                        .and_then(|v| <[f64; 2]>::try_from(v.values()).ok()),
                }),
                _ => None,
            })
            .collect();
        let solids = self
            .solids
            .iter()
            .map(|s| SceneSolid {
                effector: self.effectors[s.effector].name.to_string(),
                a: point(self.frames[s.from].kin.position()),
                b: point(self.frames[s.to].kin.position()),
                radius: s.radius,
                pressing: s.force > 0.0,
            })
            .collect();
        Scene {
            links,
            bodies,
            cameras,
            solids,
        }
    }
}
