//! The simulator: one robot in a parry3d world, stepped at a fixed period.
//!
//! Time is the simulator's own: `steps * dt`, advanced only by [`Sim::step`], so a run is
//! deterministic for a seed whatever the wall clock does. Each step the motors servo toward
//! their targets (velocity `gain * (target - q)`, bounded, within joint ranges), effectors whose
//! last command is older than the watchdog hold where they are, and every sensor is read once
//! (with seeded Gaussian noise) into a cache that [`Robot::sense`] serves until the next step.
//!
//! Sensors (see [`crate::model::SensorSpec`]):
//! - joint encoders, `configuration(<robot>.<effector>, n)`, or of the shared design's space
//!   (`pan_tilt`, `three_finger_hand`) for effectors of one design on both robots;
//! - link positions (a hand's grasp point), with their Jacobians to every effector whose joints
//!   move them;
//! - fingertip contacts, `contact(3)`: `stiffness * penetration` of each fingertip ball into the
//!   objects (parry contacts), and before contact minus `stiffness * gap` within a short range
//!   (a proximity reading, so closing on an object is progress the predicates see), with the
//!   compliant-grasp Jacobian `stiffness * finger_length` on the diagonal (closing a finger
//!   presses it in); absent when no fingertip is within that range of an object (nothing to
//!   grasp: the grasp's stimulus is missing, as in the paper);
//! - cameras, `heading(image_plane)` per saturated hue: the normalized image coordinates
//!   `(u, v) = (-y/x, -z/x)` of the nearest object of that hue in the camera frame, present only
//!   when it is in the field of view and the ray from the camera reaches it first (parry ray
//!   casts), with the analytic Jacobian to the joints that move the camera;
//! - stereo, `position` per hue (a reference resource): the hue's point triangulated from both
//!   cameras' headings;
//! - depth, `position` per hue (a reference resource; uBot-5's RGB-D camera): the point one
//!   camera sees, with the same noise on its bearing and 1% of its range.
//!
//! The robot's own links do not collide or occlude: the world is the table, obstacles and
//! objects, and the fingertips are the only parts of the robot that touch it.

use std::collections::BTreeMap;

use cb_actors::contract::{EffectorStatus, Range};
use cb_actors::robot::CommandError;
use cb_actors::{Robot, Sensed};
use cb_services::kinematics::{Chain, JointRange, Kinematics, KinematicsError};
use cb_services::math::{DMatrix, Point3, UnitVector3, Vector3};
use cb_services::resource::Resource;
use cb_services::signal::HeadingFrame;
use cb_services::world::{self, BodyKind, World};
use cb_services::{ResourceName, ResourceSet, RobotModel, Role, Signal, SignalType, stereo};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::model::{ModelSpec, RobotKind, SensorSpec};

/// Fingertip contact stiffness, N/m.
pub const CONTACT_STIFFNESS: f64 = 500.0;
/// How far before contact a fingertip senses the gap to an object, m.
pub const CONTACT_RANGE: f64 = 0.03;
/// Fingertip ball radius, m.
pub const TIP_RADIUS: f64 = 0.01;
/// Finger length (palm joint to tip), m, for the contact Jacobian.
pub const FINGER_LENGTH: f64 = 0.08;
/// Half the cameras' field of view, as a tangent (60 degrees across).
pub const HALF_FOV_TAN: f64 = 0.577;
/// Saturation above which an object's hue is seen.
pub const SATURATED: f64 = 0.5;

/// The hues a camera names, by hue angle in degrees.
pub const HUES: [(&str, f64); 6] = [
    ("red", 0.0),
    ("yellow", 60.0),
    ("green", 120.0),
    ("cyan", 180.0),
    ("blue", 240.0),
    ("magenta", 300.0),
];

/// The name of a hue angle (the nearest of [`HUES`]).
pub fn hue_name(degrees: f64) -> &'static str {
    let d = |h: f64| {
        let x = (degrees - h).rem_euclid(360.0);
        x.min(360.0 - x)
    };
    HUES.iter()
        .min_by(|a, b| d(a.1).total_cmp(&d(b.1)))
        .map(|(n, _)| *n)
        .expect("HUES is not empty")
}

/// Everything that parameterizes a simulation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimConfig {
    /// The fixed step, seconds.
    pub dt: f64,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Seconds (simulated) without a command after which an effector holds where it is.
    pub watchdog: f64,
    /// Standard deviation of joint encoder noise, rad or m.
    pub encoder_noise: f64,
    /// Standard deviation of camera noise, in normalized image coordinates.
    pub camera_noise: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            dt: 0.005,
            seed: 0,
            watchdog: 0.5,
            encoder_noise: 1e-5,
            camera_noise: 2e-4,
        }
    }
}

/// Why a simulation could not be built or changed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    #[error("the model names joint `{0}`, which the URDF does not move")]
    Joint(String),
    #[error("bad simulation settings: {0}")]
    Config(String),
    #[error("no effector `{0}`")]
    NoEffector(String),
    #[error(transparent)]
    Command(#[from] CommandError),
}

#[derive(Clone, Debug)]
struct Joint {
    range: JointRange,
    q: f64,
    target: f64,
}

#[derive(Clone, Debug)]
struct Effector {
    name: ResourceName,
    ty: SignalType,
    joints: Vec<usize>,
    gain: f64,
    max_velocity: f64,
    last_command: Option<f64>,
    holding: bool,
}

/// A chain from the root to a link, with its joints' places in the joint state.
#[derive(Clone, Debug)]
struct Frame {
    chain: Chain,
    joints: Vec<usize>,
    kin: Kinematics,
}

#[derive(Clone, Copy, Debug)]
enum Source {
    Joints(usize),
    Position(usize),
    Contact {
        hand: usize,
        tips: [usize; 3],
    },
    Camera {
        frame: usize,
        hue: &'static str,
    },
    Stereo {
        left: usize,
        right: usize,
        hue: &'static str,
    },
    Depth {
        frame: usize,
        hue: &'static str,
    },
}

#[derive(Clone, Debug)]
struct Sensor {
    name: ResourceName,
    role: Role,
    ty: SignalType,
    source: Source,
    /// The effectors this sensor's Jacobian is declared for.
    maps: Vec<usize>,
}

/// One robot in its world (see the module documentation).
#[derive(Clone, Debug)]
pub struct Sim {
    kind: RobotKind,
    config: SimConfig,
    world: World,
    joints: Vec<Joint>,
    effectors: Vec<Effector>,
    frames: Vec<Frame>,
    sensors: Vec<Sensor>,
    readings: Vec<Sensed>,
    /// What each camera frame sees of each hue, this refresh (see [`Sim::seen`]).
    seen: Vec<(usize, &'static str, Option<Point3<f64>>)>,
    steps: u64,
    rng: ChaCha8Rng,
    tip_shape: world::SharedShape,
}

impl Sim {
    /// `kind` at home in `world`.
    pub fn new(kind: RobotKind, world: World, config: SimConfig) -> Result<Self, SimError> {
        if config.dt.is_nan() || config.dt <= 0.0 || config.dt.is_infinite() {
            return Err(SimError::Config(format!(
                "dt must be above zero, got {}",
                config.dt
            )));
        }
        if config.watchdog.is_nan() || config.watchdog <= 0.0 {
            return Err(SimError::Config(format!(
                "the watchdog must be above zero, got {}",
                config.watchdog
            )));
        }
        let noise_ok = |sd: f64| sd.is_finite() && sd >= 0.0;
        if !noise_ok(config.encoder_noise) || !noise_ok(config.camera_noise) {
            return Err(SimError::Config("noise must be at least zero".into()));
        }
        let spec = kind.spec();
        let model = RobotModel::from_urdf_str(spec.urdf)?;
        let mut sim = Self {
            kind,
            config,
            world,
            joints: Vec::new(),
            effectors: Vec::new(),
            frames: Vec::new(),
            sensors: Vec::new(),
            readings: Vec::new(),
            seen: Vec::new(),
            steps: 0,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            tip_shape: world::ball(TIP_RADIUS).expect("a positive radius"),
        };
        sim.build(&spec, &model)?;
        sim.refresh();
        Ok(sim)
    }

    /// Lays out the joint state, effectors, frames and sensors of `spec`.
    fn build(&mut self, spec: &ModelSpec, model: &RobotModel) -> Result<(), SimError> {
        let mut index: BTreeMap<String, usize> = BTreeMap::new();
        let mut frame_of: BTreeMap<String, usize> = BTreeMap::new();
        let mut frame = |sim: &mut Self, link: &str| -> Result<usize, SimError> {
            if let Some(&i) = frame_of.get(link) {
                return Ok(i);
            }
            let chain = model.chain(link)?;
            let mut joints = Vec::with_capacity(chain.dof());
            for info in chain.joints() {
                let i = *index.entry(info.name.clone()).or_insert_with(|| {
                    sim.joints.push(Joint {
                        range: info.range,
                        q: info.range.clamp(0.0),
                        target: info.range.clamp(0.0),
                    });
                    sim.joints.len() - 1
                });
                joints.push(i);
            }
            let kin = Kinematics::new(chain.dof());
            sim.frames.push(Frame { chain, joints, kin });
            frame_of.insert(link.to_string(), sim.frames.len() - 1);
            Ok(sim.frames.len() - 1)
        };
        // Every link a sensor uses, then every leaf, so every moving joint has a place.
        let mut links: Vec<&'static str> = Vec::new();
        for s in &spec.sensors {
            match s {
                SensorSpec::Position { link, .. } | SensorSpec::Camera { link, .. } => {
                    links.push(link)
                }
                SensorSpec::Contact { tips, .. } => links.extend(tips),
                _ => {}
            }
        }
        for link in &links {
            frame(self, link)?;
        }
        let leaves: Vec<String> = model.leaves().into_iter().map(str::to_string).collect();
        for leaf in &leaves {
            frame(self, leaf)?;
        }
        for e in &spec.effectors {
            let joints = e
                .joints
                .iter()
                .map(|j| {
                    index
                        .get(*j)
                        .copied()
                        .ok_or_else(|| SimError::Joint(j.to_string()))
                })
                .collect::<Result<Vec<_>, _>>()?;
            for (&j, &h) in joints.iter().zip(&e.home) {
                let q = self.joints[j].range.clamp(h);
                self.joints[j].q = q;
                self.joints[j].target = q;
            }
            self.effectors.push(Effector {
                name: name(e.name),
                ty: SignalType::configuration(
                    e.space
                        .map_or_else(|| format!("{}.{}", spec.name, e.name), str::to_string),
                    joints.len(),
                ),
                joints,
                gain: e.gain,
                max_velocity: e.max_velocity,
                last_command: None,
                holding: true,
            });
        }
        let hues = self.hues();
        for s in &spec.sensors {
            match s {
                SensorSpec::Joints { effector } => {
                    let e = self.effector_index(effector)?;
                    self.sensors.push(Sensor {
                        name: name(&format!("{effector}.joints")),
                        role: Role::Feedback,
                        ty: self.effectors[e].ty.clone(),
                        source: Source::Joints(e),
                        maps: Vec::new(),
                    });
                }
                SensorSpec::Position { name: n, link } => {
                    let f = frame_of[*link];
                    let maps = self.moved_by(f);
                    self.sensors.push(Sensor {
                        name: name(n),
                        role: Role::Feedback,
                        ty: SignalType::Position,
                        source: Source::Position(f),
                        maps,
                    });
                }
                SensorSpec::Contact { hand, tips } => {
                    let h = self.effector_index(hand)?;
                    self.sensors.push(Sensor {
                        name: name(&format!("{hand}.contact")),
                        role: Role::Feedback,
                        ty: SignalType::Contact { points: 3 },
                        source: Source::Contact {
                            hand: h,
                            tips: tips.map(|t| frame_of[t]),
                        },
                        maps: vec![h],
                    });
                }
                SensorSpec::Camera { name: n, link } => {
                    let f = frame_of[*link];
                    for &hue in &hues {
                        let maps = self.moved_by(f);
                        self.sensors.push(Sensor {
                            name: name(&format!("{n}.{hue}")),
                            role: Role::Feedback,
                            ty: SignalType::Heading {
                                frame: HeadingFrame::ImagePlane,
                            },
                            source: Source::Camera { frame: f, hue },
                            maps,
                        });
                    }
                }
                SensorSpec::Stereo { left, right } => {
                    for &hue in &hues {
                        self.sensors.push(Sensor {
                            name: name(&format!("stereo.{hue}")),
                            role: Role::Reference,
                            ty: SignalType::Position,
                            source: Source::Stereo {
                                left: frame_of[*left],
                                right: frame_of[*right],
                                hue,
                            },
                            maps: Vec::new(),
                        });
                    }
                }
                SensorSpec::Depth { camera } => {
                    let link = spec
                        .sensors
                        .iter()
                        .find_map(|s| match s {
                            SensorSpec::Camera { name, link } if name == camera => Some(*link),
                            _ => None,
                        })
                        .ok_or_else(|| SimError::NoEffector(camera.to_string()))?;
                    for &hue in &hues {
                        self.sensors.push(Sensor {
                            name: name(&format!("depth.{hue}")),
                            role: Role::Reference,
                            ty: SignalType::Position,
                            source: Source::Depth {
                                frame: frame_of[link],
                                hue,
                            },
                            maps: Vec::new(),
                        });
                    }
                }
            }
        }
        Ok(())
    }

    /// The hue names of the world's saturated objects, in [`HUES`] order.
    fn hues(&self) -> Vec<&'static str> {
        let present: Vec<&str> = self
            .world
            .objects()
            .filter(|b| b.colour().saturation() > SATURATED)
            .filter_map(|b| b.colour().hue().map(hue_name))
            .collect();
        HUES.iter()
            .map(|(n, _)| *n)
            .filter(|n| present.contains(n))
            .collect()
    }

    fn effector_index(&self, name: &str) -> Result<usize, SimError> {
        self.effectors
            .iter()
            .position(|e| e.name.as_str() == name)
            .ok_or_else(|| SimError::NoEffector(name.to_string()))
    }

    /// The effectors with a joint in frame `f`'s chain.
    fn moved_by(&self, f: usize) -> Vec<usize> {
        (0..self.effectors.len())
            .filter(|&e| {
                self.effectors[e]
                    .joints
                    .iter()
                    .any(|j| self.frames[f].joints.contains(j))
            })
            .collect()
    }

    pub fn kind(&self) -> RobotKind {
        self.kind
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// Moves a body of the world (to place objects between episodes or in tests).
    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Puts an effector's joints at `q` (clamped) at rest, as if it had always been there.
    pub fn place(&mut self, effector: &str, q: &[f64]) -> Result<(), SimError> {
        let e = self.effector_index(effector)?;
        check(&self.effectors[e], q)?;
        for (&j, &v) in self.effectors[e].joints.iter().zip(q) {
            let v = self.joints[j].range.clamp(v);
            self.joints[j].q = v;
            self.joints[j].target = v;
        }
        self.refresh();
        Ok(())
    }

    /// An effector's joint values.
    pub fn joints_of(&self, effector: &str) -> Result<Vec<f64>, SimError> {
        let e = self.effector_index(effector)?;
        Ok(self.effectors[e]
            .joints
            .iter()
            .map(|&j| self.joints[j].q)
            .collect())
    }

    /// The current reading of a sensor, by its local name.
    pub fn reading(&self, sensor: &str) -> Option<&Sensed> {
        let i = self
            .sensors
            .iter()
            .position(|s| s.name.as_str() == sensor)?;
        Some(&self.readings[i])
    }

    /// Advances time by `n` steps.
    pub fn step(&mut self, n: u64) {
        for _ in 0..n {
            self.step_once();
        }
    }

    fn step_once(&mut self) {
        let dt = self.config.dt;
        let now = self.time();
        for e in &mut self.effectors {
            let stale = e
                .last_command
                .is_none_or(|t| now - t > self.config.watchdog);
            if stale && !e.holding {
                e.holding = true;
                for &j in &e.joints {
                    self.joints[j].target = self.joints[j].q;
                }
            }
            for &j in &e.joints {
                let joint = &mut self.joints[j];
                let v = (e.gain * (joint.target - joint.q)).clamp(-e.max_velocity, e.max_velocity);
                joint.q = joint.range.clamp(joint.q + v * dt);
            }
        }
        self.steps += 1;
        self.refresh();
    }

    /// Recomputes every frame and reads every sensor.
    fn refresh(&mut self) {
        let mut q = Vec::new();
        for f in &mut self.frames {
            q.clear();
            q.extend(f.joints.iter().map(|&j| self.joints[j].q));
            f.chain
                .compute(&q, &mut f.kin)
                .expect("joint values are finite and of the chain's length");
        }
        self.seen.clear();
        let readings = (0..self.sensors.len()).map(|i| self.read(i)).collect();
        self.readings = readings;
    }

    fn gauss(&mut self, sd: f64) -> f64 {
        if sd == 0.0 {
            return 0.0;
        }
        // Box-Muller on the seeded stream.
        let u1: f64 = 1.0 - self.rng.r#gen::<f64>();
        let u2: f64 = self.rng.r#gen::<f64>();
        sd * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    fn read(&mut self, i: usize) -> Sensed {
        match self.sensors[i].source {
            Source::Joints(e) => {
                let noise = self.config.encoder_noise;
                let mut q = Vec::with_capacity(self.effectors[e].joints.len());
                for k in 0..self.effectors[e].joints.len() {
                    let j = self.effectors[e].joints[k];
                    q.push(self.joints[j].q + self.gauss(noise));
                }
                Sensed {
                    value: Signal::new(self.sensors[i].ty.clone(), q).ok(),
                    jacobians: Vec::new(),
                }
            }
            Source::Position(f) => {
                let kin = &self.frames[f].kin;
                let value = Signal::position(kin.position()).ok();
                let jacobians = self.sensors[i]
                    .maps
                    .iter()
                    .map(|&e| (self.effectors[e].name.clone(), self.columns(f, e, 0)))
                    .collect();
                Sensed { value, jacobians }
            }
            Source::Contact { hand, tips } => {
                let forces: Vec<f64> = tips.iter().map(|&t| self.tip_force(t)).collect();
                let k = CONTACT_STIFFNESS * FINGER_LENGTH;
                let near = forces
                    .iter()
                    .any(|&f| f > -CONTACT_STIFFNESS * CONTACT_RANGE);
                Sensed {
                    value: near
                        .then(|| Signal::new(self.sensors[i].ty.clone(), forces).ok())
                        .flatten(),
                    jacobians: vec![(
                        self.effectors[hand].name.clone(),
                        DMatrix::from_diagonal_element(3, 3, k),
                    )],
                }
            }
            Source::Camera { frame, hue } => match self.seen(frame, hue) {
                Some(p) => {
                    let noise = self.config.camera_noise;
                    let (u, v) = image(&self.frames[frame].kin, &p);
                    let (u, v) = (u + self.gauss(noise), v + self.gauss(noise));
                    let value = Signal::new(self.sensors[i].ty.clone(), [u, v]).ok();
                    let jacobians = self.sensors[i]
                        .maps
                        .iter()
                        .map(|&e| {
                            (
                                self.effectors[e].name.clone(),
                                self.image_jacobian(frame, e, &p),
                            )
                        })
                        .collect();
                    Sensed { value, jacobians }
                }
                None => Sensed {
                    value: None,
                    jacobians: Vec::new(),
                },
            },
            Source::Stereo { left, right, hue } => {
                let value = self.triangulate(left, right, hue);
                Sensed {
                    value,
                    jacobians: Vec::new(),
                }
            }
            Source::Depth { frame, hue } => {
                let value = self.seen(frame, hue).and_then(|p| {
                    let c = self.frames[frame].kin.position().to_owned();
                    let ray = p.coords - c;
                    let noise = self.config.camera_noise;
                    let scale = 1.0 + 0.01 * self.gauss(1.0);
                    let jitter = Vector3::new(0.0, self.gauss(noise), self.gauss(noise));
                    let point =
                        c + ray * scale + self.frames[frame].kin.rotation() * jitter * ray.norm();
                    Signal::position(&point).ok()
                });
                Sensed {
                    value,
                    jacobians: Vec::new(),
                }
            }
        }
    }

    /// Rows `row..row+3` of frame `f`'s Jacobian for effector `e`'s joints (zero for joints off
    /// the chain).
    fn columns(&self, f: usize, e: usize, row: usize) -> DMatrix<f64> {
        let frame = &self.frames[f];
        let j = frame.kin.jacobian();
        let joints = &self.effectors[e].joints;
        DMatrix::from_fn(3, joints.len(), |r, c| {
            frame
                .joints
                .iter()
                .position(|&k| k == joints[c])
                .map_or(0.0, |k| j[(row + r, k)])
        })
    }

    /// `d(u, v)/d(effector)` of a world point `p` seen from frame `f`: the point in the camera
    /// frame moves as `-R^T (v_j + w_j x (p - c))` per joint.
    fn image_jacobian(&self, f: usize, e: usize, p: &Point3<f64>) -> DMatrix<f64> {
        let kin = &self.frames[f].kin;
        let rt = kin.rotation().transpose();
        let c = kin.position();
        let pc = rt * (p.coords - c);
        let lin = self.columns(f, e, 0);
        let ang = self.columns(f, e, 3);
        let (x, y, z) = (pc.x, pc.y, pc.z);
        DMatrix::from_fn(2, lin.ncols(), |r, col| {
            let v = Vector3::new(lin[(0, col)], lin[(1, col)], lin[(2, col)]);
            let w = Vector3::new(ang[(0, col)], ang[(1, col)], ang[(2, col)]);
            let d = -(rt * (v + w.cross(&(p.coords - c))));
            if r == 0 {
                // u = -y/x
                -(d.y * x - y * d.x) / (x * x)
            } else {
                -(d.z * x - z * d.x) / (x * x)
            }
        })
    }

    /// [`sees`](Self::sees), computed once per frame and hue in a refresh (the world and the
    /// frames do not move within one).
    fn seen(&mut self, f: usize, hue: &'static str) -> Option<Point3<f64>> {
        if let Some((_, _, p)) = self.seen.iter().find(|(g, h, _)| *g == f && *h == hue) {
            return *p;
        }
        let p = self.sees(f, hue);
        self.seen.push((f, hue, p));
        p
    }

    /// The centre of the nearest object of `hue` that frame `f`'s camera sees: in front, within
    /// the field of view, and reached first by the ray from the camera.
    fn sees(&self, f: usize, hue: &str) -> Option<Point3<f64>> {
        let kin = &self.frames[f].kin;
        let c = Point3::from(*kin.position());
        let rt = kin.rotation().transpose();
        self.world
            .objects()
            .filter(|b| b.colour().saturation() > SATURATED)
            .filter(|b| b.colour().hue().map(hue_name) == Some(hue))
            .filter_map(|b| {
                let p = Point3::from(b.pose().translation.vector);
                let pc = rt * (p - c);
                let in_view = pc.x > 0.05
                    && (pc.y / pc.x).abs() < HALF_FOV_TAN
                    && (pc.z / pc.x).abs() < HALF_FOV_TAN;
                if !in_view {
                    return None;
                }
                let dir = UnitVector3::new_normalize(p - c);
                let hit = self.world.cast_ray(&c, &dir, (p - c).norm())?;
                (hit.body.name() == b.name()).then_some((p, pc.x))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(p, _)| p)
    }

    /// The hue's point triangulated from both cameras' (noisy) image headings.
    fn triangulate(&mut self, left: usize, right: usize, hue: &'static str) -> Option<Signal> {
        let l = self.seen(left, hue)?;
        let r = self.seen(right, hue)?;
        let noise = self.config.camera_noise;
        let heading = |sim: &mut Self, f: usize, p: &Point3<f64>| {
            let (u, v) = image(&sim.frames[f].kin, p);
            let (u, v) = (u + sim.gauss(noise), v + sim.gauss(noise));
            // The camera looks along +x; (u, v) = (-y/x, -z/x).
            let dir = Vector3::new(1.0, -u, -v);
            stereo::heading(&dir)
        };
        let hl = heading(self, left, &l);
        let hr = heading(self, right, &r);
        let poses = [self.frames[left].kin.pose(), self.frames[right].kin.pose()];
        let t = stereo::triangulate([&poses[0], &poses[1]], [hl, hr]).ok()?;
        Signal::position(&t.point.coords).ok()
    }

    /// The contact magnitude at fingertip frame `f`: stiffness times its deepest penetration
    /// into an object; before contact, minus stiffness times the gap to the nearest object,
    /// out to [`CONTACT_RANGE`] (so a closing hand sees its potential fall before it touches);
    /// `-stiffness * range` when nothing is in range.
    fn tip_force(&self, f: usize) -> f64 {
        let pose = self.frames[f].kin.pose();
        let contacts = self
            .world
            .contacts(self.tip_shape.as_ref(), &pose, CONTACT_RANGE)
            .unwrap_or_default();
        let gap = contacts
            .iter()
            .filter(|(b, _)| b.kind() == BodyKind::Object)
            .map(|(_, c)| c.dist)
            .fold(CONTACT_RANGE, f64::min);
        -CONTACT_STIFFNESS * gap
    }
}

/// `(u, v) = (-y/x, -z/x)` of world point `p` in the camera frame of `kin`.
fn image(kin: &Kinematics, p: &Point3<f64>) -> (f64, f64) {
    let pc = kin.rotation().transpose() * (p.coords - kin.position());
    (-pc.y / pc.x, -pc.z / pc.x)
}

fn name(s: &str) -> ResourceName {
    ResourceName::new(s).expect("the models' resource names are valid")
}

fn check(e: &Effector, q: &[f64]) -> Result<(), CommandError> {
    if q.len() != e.joints.len() {
        return Err(CommandError::Dimension {
            effector: e.name.clone(),
            expected: e.joints.len(),
            got: q.len(),
        });
    }
    if let Some(index) = q.iter().position(|v| !v.is_finite()) {
        return Err(CommandError::NotFinite {
            effector: e.name.clone(),
            index,
        });
    }
    Ok(())
}

impl Robot for Sim {
    fn resources(&self) -> ResourceSet {
        let mut set = ResourceSet::new();
        for e in &self.effectors {
            set.add(Resource::new(e.name.clone(), Role::Effector, e.ty.clone()))
                .expect("effector names are distinct");
        }
        for s in &self.sensors {
            set.add(Resource::new(s.name.clone(), s.role, s.ty.clone()))
                .expect("sensor names are distinct");
        }
        for s in &self.sensors {
            for &e in &s.maps {
                set.declare_jacobian(&s.name, &self.effectors[e].name)
                    .expect("both were added");
            }
        }
        set
    }

    fn time(&self) -> f64 {
        self.steps as f64 * self.config.dt
    }

    fn sense(&self, sensor: &ResourceName) -> Option<Sensed> {
        let i = self.sensors.iter().position(|s| &s.name == sensor)?;
        Some(self.readings[i].clone())
    }

    fn effector(&self, name: &ResourceName) -> Option<EffectorStatus> {
        let e = self.effectors.iter().find(|e| &e.name == name)?;
        Some(EffectorStatus {
            ty: e.ty.clone(),
            position: e.joints.iter().map(|&j| self.joints[j].q).collect(),
            ranges: e
                .joints
                .iter()
                .map(|&j| Range::from_range(&self.joints[j].range))
                .collect(),
            target: e.joints.iter().map(|&j| self.joints[j].target).collect(),
            holding: e.holding,
            watchdog: self.config.watchdog,
            time: self.time(),
        })
    }

    fn command(&mut self, effector: &ResourceName, position: &[f64]) -> Result<(), CommandError> {
        let now = self.time();
        let e = self
            .effectors
            .iter_mut()
            .find(|e| &e.name == effector)
            .ok_or_else(|| CommandError::NoEffector(effector.clone()))?;
        check(e, position)?;
        for (&j, &v) in e.joints.iter().zip(position) {
            self.joints[j].target = self.joints[j].range.clamp(v);
        }
        e.last_command = Some(now);
        e.holding = false;
        Ok(())
    }
}

#[cfg(test)]
mod tests;
