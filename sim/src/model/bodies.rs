//! Bodies of a scene as a file gives them (a scene file's `bodies`, a robot description's
//! `[[bodies]]`): the same fields in JSON and TOML.

use cb_services::math::{Isometry3, Translation3, UnitQuaternion, Vector3};
use cb_services::world::{self, Body, Colour, World, WorldError};
use serde::Deserialize;

/// One body: a table, an obstacle or a coloured object. Unknown fields are refused.
///
/// Shapes: `cuboid` (`half_extents`), `ball` (`radius`), `capsule` (`half_height`, `radius`,
/// along local z) and `cylinder` (`half_height`, `radius`, along local y). `position` and `rpy`
/// (roll, pitch, yaw in radians, as in URDF) default to zero; `colour` is RGB in [0, 1] (objects
/// only; obstacles are grey). Distances are metres.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodySpec {
    pub name: String,
    pub kind: BodyKindSpec,
    pub shape: ShapeSpec,
    #[serde(default)]
    pub position: [f64; 3],
    #[serde(default)]
    pub rpy: [f64; 3],
    #[serde(default)]
    pub colour: Option<[f64; 3]>,
}

/// Whether a body is in the way or something to find and grasp.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyKindSpec {
    Obstacle,
    Object,
}

/// A body's shape (see [`BodySpec`]).
#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeSpec {
    Cuboid { half_extents: [f64; 3] },
    Ball { radius: f64 },
    Capsule { half_height: f64, radius: f64 },
    Cylinder { half_height: f64, radius: f64 },
}

/// Why a body could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BodyError {
    #[error("body `{name}`: {source}")]
    World {
        name: String,
        #[source]
        source: WorldError,
    },
    #[error("body `{0}`: obstacles have no colour (they are grey)")]
    ColouredObstacle(String),
}

impl BodySpec {
    /// The body this spec describes.
    pub fn build(&self) -> Result<Body, BodyError> {
        let fail = |source| BodyError::World {
            name: self.name.clone(),
            source,
        };
        let shape = match self.shape {
            ShapeSpec::Cuboid { half_extents } => world::cuboid(Vector3::from(half_extents)),
            ShapeSpec::Ball { radius } => world::ball(radius),
            ShapeSpec::Capsule {
                half_height,
                radius,
            } => world::capsule(half_height, radius),
            ShapeSpec::Cylinder {
                half_height,
                radius,
            } => world::cylinder(half_height, radius),
        }
        .map_err(fail)?;
        let [r, p, y] = self.rpy;
        let pose = Isometry3::from_parts(
            Translation3::from(Vector3::from(self.position)),
            UnitQuaternion::from_euler_angles(r, p, y),
        );
        match self.kind {
            BodyKindSpec::Obstacle => {
                if self.colour.is_some() {
                    return Err(BodyError::ColouredObstacle(self.name.clone()));
                }
                Body::obstacle(&self.name, shape, pose).map_err(fail)
            }
            BodyKindSpec::Object => {
                let [r, g, b] = self.colour.unwrap_or([0.5, 0.5, 0.5]);
                Body::object(&self.name, shape, pose, Colour::rgb(r, g, b).map_err(fail)?)
                    .map_err(fail)
            }
        }
    }
}

/// The world of `bodies`, in order.
pub fn world_of(bodies: &[BodySpec]) -> Result<World, BodyError> {
    let mut world = World::new();
    for spec in bodies {
        world
            .add(spec.build()?)
            .map_err(|source| BodyError::World {
                name: spec.name.clone(),
                source,
            })?;
    }
    Ok(world)
}
