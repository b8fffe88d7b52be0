//! The picture of a robot in its world that a simulated robot's service adds to its state
//! (`scene`), for viewers such as `cb console`.

use serde::{Deserialize, Serialize};

/// A picture of a robot in its world now, in the world frame (metres): its kinematic chains,
/// the bodies around it, and what its cameras see.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Each chain from the robot's base to a link it senses (a hand, a fingertip, a camera):
    /// the base, every moving joint's origin, and the link.
    pub links: Vec<SceneLink>,
    pub bodies: Vec<SceneBody>,
    pub cameras: Vec<SceneCamera>,
    /// The robot's solid parts (its effectors' bodies), if it has any.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub solids: Vec<SceneSolid>,
}

/// One solid part of a robot in a [`Scene`]: a capsule from `a` to `b`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneSolid {
    /// The effector whose part it is (its `<effector>.collision` reports it).
    pub effector: String,
    pub a: [f64; 3],
    pub b: [f64; 3],
    pub radius: f64,
    /// Whether it pushed against an obstacle this step.
    pub pressing: bool,
}

/// One chain of a [`Scene`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneLink {
    /// The link at its end.
    pub name: String,
    pub points: Vec<[f64; 3]>,
}

/// One body of a [`Scene`]: its bounding box, and its radius when it is a ball.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneBody {
    pub name: String,
    /// `obstacle` or `object` (clients show any other as a body to avoid).
    pub kind: String,
    pub centre: [f64; 3],
    pub min: [f64; 3],
    pub max: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    /// Red, green and blue, 0 to 1.
    pub colour: [f64; 3],
}

/// What one camera sensor sees: a hue's heading on the image plane (`null` when out of view).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneCamera {
    /// The sensor (`left_camera.red`).
    pub name: String,
    pub position: [f64; 3],
    pub heading: Option<[f64; 2]>,
}
