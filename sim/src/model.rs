//! The simulated robots: which URDF, which joints form each effector, which sensors they carry,
//! their home poses, and the scenes they start in.

use cb_services::math::{Isometry3, Translation3, UnitQuaternion, Vector3};
use cb_services::world::{self, Body, Colour, World, WorldError};

/// A group of joints commanded together. Every motor is a bounded first-order servo: velocity
/// `gain * (target - q)`, at most `max_velocity`. For uBot-5's base this is its velocity
/// control: a position command is turned into the velocity set-point toward it.
#[derive(Clone, Debug)]
pub struct EffectorSpec {
    pub name: &'static str,
    pub joints: Vec<&'static str>,
    /// Servo gain (1/s) and velocity limit (rad/s or m/s).
    pub gain: f64,
    pub max_velocity: f64,
    /// The pose the robot starts in.
    pub home: Vec<f64>,
    /// The configuration space its joints span, when it is a shared design (`pan_tilt`,
    /// `three_finger_hand`): the same kind of effector on two robots has one type, so a schema
    /// written for one fits the other. `None`: its own space, `<robot>.<effector>`.
    pub space: Option<&'static str>,
}

/// A sensor and where its signal comes from.
#[derive(Clone, Debug)]
pub enum SensorSpec {
    /// The encoders of an effector's joints: `<effector>.joints`.
    Joints { effector: &'static str },
    /// The Cartesian position of a link: `<name>`.
    Position {
        name: &'static str,
        link: &'static str,
    },
    /// Fingertip contact magnitudes of a hand (one per finger): `<hand>.contact`.
    Contact {
        hand: &'static str,
        tips: [&'static str; 3],
    },
    /// A camera at `link` looking along its +x axis, reporting the image-plane heading of each
    /// saturated hue in view: `<name>.<hue>`.
    Camera {
        name: &'static str,
        link: &'static str,
    },
    /// The 3D position of each saturated hue both cameras see, triangulated: `stereo.<hue>`.
    Stereo {
        left: &'static str,
        right: &'static str,
    },
    /// The 3D position of each saturated hue one camera sees, from its depth channel (an RGB-D
    /// camera): `depth.<hue>`.
    Depth { camera: &'static str },
}

/// A robot model: URDF, effectors and sensors.
#[derive(Clone, Debug)]
pub struct ModelSpec {
    pub name: &'static str,
    pub urdf: &'static str,
    pub effectors: Vec<EffectorSpec>,
    pub sensors: Vec<SensorSpec>,
}

/// Which robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RobotKind {
    Dexter,
    Ubot5,
}

impl RobotKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::Dexter => "dexter",
            Self::Ubot5 => "ubot5",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "dexter" => Some(Self::Dexter),
            "ubot5" => Some(Self::Ubot5),
            _ => None,
        }
    }

    pub fn spec(self) -> ModelSpec {
        match self {
            Self::Dexter => dexter(),
            Self::Ubot5 => ubot5(),
        }
    }

    /// The scene the robot starts in when none is given.
    pub fn default_world(self) -> World {
        match self {
            Self::Dexter => dexter_world(),
            Self::Ubot5 => ubot5_world(),
        }
        .expect("the built-in scenes are valid")
    }
}

fn arm(side: &'static str, joints: [&'static str; 7], home: [f64; 7]) -> EffectorSpec {
    EffectorSpec {
        name: side,
        joints: joints.to_vec(),
        gain: 20.0,
        max_velocity: 1.5,
        home: home.to_vec(),
        space: None,
    }
}

fn hand(name: &'static str, joints: [&'static str; 3]) -> EffectorSpec {
    EffectorSpec {
        name,
        joints: joints.to_vec(),
        gain: 20.0,
        max_velocity: 1.5,
        home: vec![0.0; 3],
        space: Some("three_finger_hand"),
    }
}

/// The encoders of both arms, both hands and the head, both hands' grasp-point positions and
/// fingertip contacts: the same on both robots.
fn limb_sensors() -> [SensorSpec; 9] {
    [
        SensorSpec::Joints {
            effector: "right_arm",
        },
        SensorSpec::Joints {
            effector: "left_arm",
        },
        SensorSpec::Joints {
            effector: "right_hand",
        },
        SensorSpec::Joints {
            effector: "left_hand",
        },
        SensorSpec::Joints { effector: "head" },
        SensorSpec::Position {
            name: "right_hand.position",
            link: "right_grasp",
        },
        SensorSpec::Position {
            name: "left_hand.position",
            link: "left_grasp",
        },
        SensorSpec::Contact {
            hand: "right_hand",
            tips: ["right_f1_tip", "right_f2_tip", "right_f3_tip"],
        },
        SensorSpec::Contact {
            hand: "left_hand",
            tips: ["left_f1_tip", "left_f2_tip", "left_f3_tip"],
        },
    ]
}

fn head(home: [f64; 2]) -> EffectorSpec {
    EffectorSpec {
        name: "head",
        joints: vec!["head_pan", "head_tilt"],
        gain: 25.0,
        max_velocity: 3.0,
        home: home.to_vec(),
        space: Some("pan_tilt"),
    }
}

/// Dexter: two 7-DOF arms with three-finger hands, a pan/tilt stereo head; fixed base.
fn dexter() -> ModelSpec {
    let arm_home = [0.0; 7];
    ModelSpec {
        name: "dexter",
        urdf: include_str!("../../models/dexter.urdf"),
        effectors: vec![
            arm(
                "right_arm",
                [
                    "right_j1", "right_j2", "right_j3", "right_j4", "right_j5", "right_j6",
                    "right_j7",
                ],
                arm_home,
            ),
            arm(
                "left_arm",
                [
                    "left_j1", "left_j2", "left_j3", "left_j4", "left_j5", "left_j6", "left_j7",
                ],
                arm_home,
            ),
            hand("right_hand", ["right_f1", "right_f2", "right_f3"]),
            hand("left_hand", ["left_f1", "left_f2", "left_f3"]),
            head([0.0, 0.0]),
        ],
        sensors: limb_sensors()
            .into_iter()
            .chain([
                SensorSpec::Camera {
                    name: "left_camera",
                    link: "left_camera",
                },
                SensorSpec::Camera {
                    name: "right_camera",
                    link: "right_camera",
                },
                SensorSpec::Stereo {
                    left: "left_camera",
                    right: "right_camera",
                },
            ])
            .collect(),
    }
}

/// uBot-5: a planar base (x, y, yaw; velocity controlled), two 4-DOF arms with three-finger
/// hands, a pan/tilt head with one RGB-D camera.
fn ubot5() -> ModelSpec {
    let arm4 = |name, joints: [&'static str; 4]| EffectorSpec {
        name,
        joints: joints.to_vec(),
        gain: 20.0,
        max_velocity: 1.5,
        home: vec![0.3, 0.0, 0.0, 0.0],
        space: None,
    };
    ModelSpec {
        name: "ubot5",
        urdf: include_str!("../../models/ubot5.urdf"),
        effectors: vec![
            EffectorSpec {
                name: "base",
                joints: vec!["base_x", "base_y", "base_yaw"],
                gain: 5.0,
                max_velocity: 0.5,
                home: vec![0.0; 3],
                space: None,
            },
            arm4(
                "right_arm",
                ["right_j1", "right_j2", "right_j3", "right_j4"],
            ),
            arm4("left_arm", ["left_j1", "left_j2", "left_j3", "left_j4"]),
            hand("right_hand", ["right_f1", "right_f2", "right_f3"]),
            hand("left_hand", ["left_f1", "left_f2", "left_f3"]),
            head([0.0, 0.5]),
        ],
        sensors: vec![SensorSpec::Joints { effector: "base" }]
            .into_iter()
            .chain(limb_sensors())
            .chain([
                SensorSpec::Camera {
                    name: "camera",
                    link: "camera",
                },
                SensorSpec::Depth { camera: "camera" },
            ])
            .collect(),
    }
}

fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
}

/// Dexter's table: top at z = 0.70 over x 0.35..1.05; a red ball within reach of the right
/// hand, a blue block further left, a grey post at the back.
fn dexter_world() -> Result<World, WorldError> {
    let mut w = World::new();
    w.add(Body::obstacle(
        "table",
        world::cuboid(Vector3::new(0.35, 0.6, 0.02))?,
        at(0.70, 0.0, 0.68),
    )?)?;
    w.add(Body::object(
        "red_ball",
        world::ball(0.04)?,
        at(0.58, -0.22, 0.74),
        Colour::rgb(0.9, 0.1, 0.1)?,
    )?)?;
    w.add(Body::object(
        "blue_block",
        world::cuboid(Vector3::new(0.03, 0.03, 0.03))?,
        at(0.62, 0.25, 0.73),
        Colour::rgb(0.1, 0.2, 0.9)?,
    )?)?;
    w.add(Body::obstacle(
        "post",
        world::cuboid(Vector3::new(0.03, 0.03, 0.2))?,
        at(0.95, 0.0, 0.90),
    )?)?;
    Ok(w)
}

/// uBot-5's low table (top z = 0.30) with a red ball on it in front of the right hand.
fn ubot5_world() -> Result<World, WorldError> {
    let mut w = World::new();
    w.add(Body::obstacle(
        "table",
        world::cuboid(Vector3::new(0.2, 0.4, 0.02))?,
        at(0.45, 0.0, 0.28),
    )?)?;
    w.add(Body::object(
        "red_ball",
        world::ball(0.035)?,
        at(0.32, -0.12, 0.335),
        Colour::rgb(0.9, 0.1, 0.1)?,
    )?)?;
    Ok(w)
}
