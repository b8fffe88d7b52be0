//! The simulated robots: a URDF and a robot description file beside it that says which chains
//! are effectors, which links carry sensors, where the robot is mounted, and the scene it
//! starts in (the format: `docs/ROBOT_DESCRIPTION.md`, read by [`description`]).
//!
//! Dexter and uBot-5 are described that way too (`models/dexter.robot.toml`,
//! `models/ubot5.robot.toml`, compiled in: [`Model::builtin`]); any other robot is read from its
//! files ([`Model::load`]).

use std::path::Path;
use std::sync::{Arc, OnceLock};

use cb_services::RobotModel;
use cb_services::math::Isometry3;
use cb_services::world::World;

pub mod bodies;
pub mod description;

pub use description::DescriptionError;

/// A group of joints commanded together. Every motor is a bounded first-order servo: velocity
/// `gain * (target - q)`, at most `max_velocity`. For uBot-5's base this is its velocity
/// control: a position command is turned into the velocity set-point toward it.
#[derive(Clone, Debug, PartialEq)]
pub struct EffectorSpec {
    pub name: String,
    /// Its moving joints, in chain order (a hand: finger by finger).
    pub joints: Vec<String>,
    /// Servo gain (1/s) and velocity limit (rad/s or m/s).
    pub gain: f64,
    pub max_velocity: f64,
    /// The pose the robot starts in.
    pub home: Vec<f64>,
    /// The configuration space its joints span, when it is a shared design (`pan_tilt`,
    /// `three_finger_hand`): the same kind of effector on two robots has one type, so a schema
    /// written for one fits the other. `None`: its own space, `<robot>.<effector>`.
    pub space: Option<String>,
    /// The links of the chain it drives, base and tip (`None` for a hand, whose joints branch).
    pub chain: Option<(String, String)>,
    /// The solid parts of its links ([`LinkBody`]): they slide along obstacles or stop there,
    /// are sensed as `<effector>.collision`, and occlude the cameras.
    pub bodies: Vec<LinkBody>,
}

/// A capsule between the origins of two URDF links (the ends of one rigid part: an upper arm
/// from the shoulder's link frame to the elbow's), moved by its effector.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkBody {
    pub from: String,
    pub to: String,
    /// Its radius, m.
    pub radius: f64,
}

/// A sensor and where its signal comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum SensorSpec {
    /// The encoders of an effector's joints: `<effector>.joints`.
    Joints { effector: String },
    /// The Cartesian position of a link: `<name>`.
    Position { name: String, link: String },
    /// Fingertip contact magnitudes of a hand (one per finger): `<hand>.contact`.
    Contact { hand: String, tips: Vec<String> },
    /// A camera at `link` looking along its +x axis, reporting the image-plane heading of each
    /// saturated hue in view: `<name>.<hue>`.
    Camera { name: String, link: String },
    /// The 3D position of each saturated hue both cameras see, triangulated: `stereo.<hue>`.
    Stereo { left: String, right: String },
    /// The 3D position of each saturated hue one camera sees, from its depth channel (an RGB-D
    /// camera): `depth.<hue>`.
    Depth { camera: String },
    /// The force with which each of an effector's [`LinkBody`]s pushes into an obstacle (its
    /// motion there slid or stopped): `<effector>.collision`.
    Collision { effector: String },
}

/// Where an episode puts the red ball.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Uniform ranges of the ball's centre in the world frame.
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub z: f64,
}

/// A planning grid over some position sensors' space, on which harmonic controllers with a goal
/// plan (the world's obstacles rasterized, [`cb_services::world::Occupancy`]): a volume for
/// hands, or a planar slab for a base's footprint.
#[derive(Clone, Debug, PartialEq)]
pub struct Planning {
    /// The position sensors it serves; `None`: every one no other grid names.
    pub sensors: Option<Vec<String>>,
    /// The side of a cell (metres).
    pub cell: f64,
    /// How far every free cell stays from the obstacles (metres): a base's radius.
    pub margin: f64,
    /// The box covered, world frame (a planar grid ignores `z`); `None`: the episodes'
    /// placement region and its sensors' homes, with [`Planning::PAD`] around them.
    pub bounds: Option<[[f64; 3]; 2]>,
    /// For a planar grid, the slab `[bottom, top]` its footprint stands for; `None`: a volume.
    pub slab: Option<[f64; 2]>,
    /// How far from a goal the free cell it is planned to may be; `None`: the grid's default
    /// (`margin` and a cell's diagonal: an object resting on an obstacle).
    pub goal_within: Option<f64>,
}

impl Planning {
    /// A cell's side when the description gives none.
    pub const CELL: f64 = 0.04;
    /// The margin when the description gives none.
    pub const MARGIN: f64 = 0.02;
    /// The room left around the default box.
    pub const PAD: f64 = 0.15;
    /// The most cells a grid may have.
    pub const MAX_CELLS: usize = 1 << 20;
}

impl Default for Planning {
    fn default() -> Self {
        Self {
            sensors: None,
            cell: Self::CELL,
            margin: Self::MARGIN,
            bounds: None,
            slab: None,
            goal_within: None,
        }
    }
}

/// A robot the simulator can run: its URDF, effectors, sensors, mount and scene (see the
/// module documentation). Cheap to clone.
#[derive(Clone, Debug)]
pub struct Model {
    inner: Arc<Inner>,
}

#[derive(Debug)]
struct Inner {
    name: String,
    urdf: RobotModel,
    urdf_text: Arc<str>,
    mount: Isometry3<f64>,
    effectors: Vec<EffectorSpec>,
    sensors: Vec<SensorSpec>,
    world: World,
    look: Option<Placement>,
    reach: Option<Placement>,
    planning: Vec<Planning>,
}

/// The robots the simulator knows by name, with their description files.
const BUILTIN: [(&str, &str, &str); 2] = [
    (
        "dexter",
        include_str!("../../../models/dexter.robot.toml"),
        include_str!("../../../models/dexter.urdf"),
    ),
    (
        "ubot5",
        include_str!("../../../models/ubot5.robot.toml"),
        include_str!("../../../models/ubot5.urdf"),
    ),
];

impl Model {
    /// The names of the built-in robots.
    pub const BUILTIN: [&'static str; 2] = [BUILTIN[0].0, BUILTIN[1].0];

    /// Dexter: two 7-DOF arms with three-finger hands, a pan/tilt stereo head; fixed base.
    pub fn dexter() -> Self {
        Self::builtin("dexter").expect("dexter is built in")
    }

    /// Dexter with solid arms: each upper arm (5 cm radius) and forearm (4 cm) a [`LinkBody`].
    /// The built-in Dexter's arms are not solid yet (`docs/ROBOT_DESCRIPTION.md`, Solid links):
    /// at its table's height a solid forearm meets the table's edge on most reaches, and with
    /// the table lowered clear of it REACHGRAB learns slower (`BENCHMARKS.md`, Solid links).
    /// The tests and the simulation bench of solid links use this one.
    pub fn dexter_solid_arms() -> Self {
        let (_, text, urdf) = BUILTIN[0];
        let mut text = text.to_string();
        for side in ["right", "left"] {
            let tip = format!("tip = \"{side}_grasp\"\n");
            let bodies = format!(
                "{tip}bodies = [{{ from = \"{side}_l3\", to = \"{side}_l4\", radius = 0.05 }}, \
                 {{ from = \"{side}_l4\", to = \"{side}_l5\", radius = 0.04 }}]\n"
            );
            text = text.replacen(&tip, &bodies, 1);
        }
        description::parse(&text, urdf).expect("Dexter with solid arms reads (a test checks)")
    }

    /// uBot-5: a planar base (x, y, yaw; velocity controlled), two 4-DOF arms with three-finger
    /// hands, a pan/tilt head with one RGB-D camera.
    pub fn ubot5() -> Self {
        Self::builtin("ubot5").expect("ubot5 is built in")
    }

    /// The built-in robot named `name`.
    pub fn builtin(name: &str) -> Option<Self> {
        static MODELS: OnceLock<Vec<Model>> = OnceLock::new();
        let models = MODELS.get_or_init(|| {
            BUILTIN
                .iter()
                .map(|(name, text, urdf)| {
                    description::parse(text, urdf).unwrap_or_else(|e| {
                        panic!("the built-in {name} reads (a test checks): {e}")
                    })
                })
                .collect()
        });
        models.iter().find(|m| m.name() == name).cloned()
    }

    /// The robot a description file gives, with the URDF it names (relative to the file) or
    /// `urdf` when given.
    pub fn load(description: &Path, urdf: Option<&Path>) -> Result<Self, DescriptionError> {
        description::load(description, urdf)
    }

    /// Its name: the node it is served as unless told otherwise.
    pub fn name(&self) -> &str {
        &self.inner.name
    }

    /// Its kinematics.
    pub fn urdf(&self) -> &RobotModel {
        &self.inner.urdf
    }

    /// Its URDF, as read.
    pub fn urdf_text(&self) -> &Arc<str> {
        &self.inner.urdf_text
    }

    /// The pose of the URDF's root link in the world.
    pub fn mount(&self) -> &Isometry3<f64> {
        &self.inner.mount
    }

    pub fn effectors(&self) -> &[EffectorSpec] {
        &self.inner.effectors
    }

    /// Its sensors, in the order they are read each step.
    pub fn sensors(&self) -> &[SensorSpec] {
        &self.inner.sensors
    }

    /// The scene the robot starts in when none is given.
    pub fn default_world(&self) -> World {
        self.inner.world.clone()
    }

    /// The planning grids over its position sensors' spaces (one volume over every one, when
    /// the description gives none).
    pub fn planning(&self) -> &[Planning] {
        &self.inner.planning
    }

    /// Where episodes put the red ball: for tasks that `reach`, within (and beyond) the arm's
    /// span; otherwise anywhere it can be looked at. `None`: the description gives none.
    pub fn placement(&self, reach: bool) -> Option<Placement> {
        if reach {
            self.inner.reach.or(self.inner.look)
        } else {
            self.inner.look
        }
    }
}

#[cfg(test)]
mod tests;
