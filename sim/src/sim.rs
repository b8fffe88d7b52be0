//! The simulator: one robot in a parry3d world, stepped at a fixed period.
//!
//! Time is the simulator's own: `steps * dt`, advanced only by [`Sim::step`], so a run is
//! deterministic for a seed whatever the wall clock does. Each step the motors servo toward
//! their targets (velocity `gain * (target - q)`, bounded, within joint ranges), effectors whose
//! last command is older than the watchdog hold where they are. After the last of the steps one
//! call to [`Sim::step`] makes, every sensor is read once (with seeded Gaussian noise) into a
//! cache that [`Robot::sense`] serves until the next call. The noise of a reading is drawn from
//! a stream of its own, numbered by the step it is made at, so a reading depends only on the
//! seed, the state and the step: stepping twice in one call or in two gives the same readings.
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
//! - `<effector>.collision`, `contact(n)`: the pushes of an effector's solid links into the
//!   obstacles ([`body`]: capsules that slide along an obstacle or stop at it, and occlude the
//!   cameras).
//!
//! Links that are no effector's body do not collide or occlude, and bodies do not collide with
//! each other; the fingertips are the only parts of the robot that touch objects.

use std::collections::BTreeMap;
use std::sync::Arc;

use cb_actors::robot::CommandError;
use cb_actors::{Robot, Sensed};
use cb_services::kinematics::{Chain, JointRange, KinematicsError};
use cb_services::math::{Isometry3, Point3};
use cb_services::signal::HeadingFrame;
use cb_services::world::{self, World};
use cb_services::{ResourceName, Role, SignalType};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::model::description::MAX_TIPS;
use crate::model::{Model, SensorSpec};
use frames::Frame;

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
        // `rem_euclid` without its division where the difference is already in range (the
        // same value: a hue is in [0, 360)).
        let x = degrees - h;
        let x = if (0.0..360.0).contains(&x) {
            x
        } else if x > -360.0 && x < 0.0 {
            x + 360.0
        } else {
            x.rem_euclid(360.0)
        };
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

#[derive(Clone, Copy, Debug)]
enum Source {
    Joints(usize),
    Position(usize),
    Contact {
        hand: usize,
        tips: [usize; MAX_TIPS],
        count: usize,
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
    /// The solids of an effector.
    Collision(usize),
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
    model: Model,
    config: SimConfig,
    world: World,
    joints: Vec<Joint>,
    effectors: Vec<Effector>,
    frames: Vec<Frame>,
    sensors: Vec<Sensor>,
    readings: Vec<Sensed>,
    /// What each camera frame sees of each hue, this refresh (see [`Sim::seen`]).
    seen: Vec<(usize, &'static str, Option<Point3<f64>>)>,
    /// What each camera frame saw of each hue when it last looked, kept while nothing it
    /// depends on moved (see [`Sim::sight`]).
    sights: Vec<sensing::Sight>,
    /// Goes up with every change to the world (each [`Sim::world_mut`]).
    world_epoch: u64,
    /// Values gathered for a reading (kept from step to step).
    scratch: Vec<f64>,
    steps: u64,
    rng: ChaCha8Rng,
    tip_shape: world::SharedShape,
    /// The chain each chain effector drives, in the URDF's frame (for manipulability).
    chains: Vec<(ResourceName, Arc<Chain>)>,
    /// The planning grids of the position sensors with the obstacles rasterized on them (for
    /// harmonic controllers with a goal).
    planning: Vec<planning::Planned>,
    /// Whether the world may have changed since the grids were rasterized.
    world_changed: bool,
    /// How many times a planning grid was rasterized again since the start (the robot's
    /// `planning_revision`, which its frames carry).
    planning_revision: u64,
    /// The robot's solid parts (see [`body`]), and the frames at their ends.
    solids: Vec<body::Solid>,
    solid_frames: Vec<usize>,
    /// Every joint's value before this step's motion.
    before: Vec<f64>,
}

impl Sim {
    /// `model` at home in `world`.
    pub fn new(model: &Model, world: World, config: SimConfig) -> Result<Self, SimError> {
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
        let mut sim = Self {
            model: model.clone(),
            config,
            world,
            joints: Vec::new(),
            effectors: Vec::new(),
            frames: Vec::new(),
            sensors: Vec::new(),
            readings: Vec::new(),
            seen: Vec::new(),
            sights: Vec::new(),
            world_epoch: 0,
            scratch: Vec::new(),
            steps: 0,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            tip_shape: world::ball(TIP_RADIUS).expect("a positive radius"),
            chains: Vec::new(),
            planning: Vec::new(),
            world_changed: false,
            planning_revision: 0,
            solids: Vec::new(),
            solid_frames: Vec::new(),
            before: Vec::new(),
        };
        sim.build(model)?;
        sim.share_prefixes();
        sim.refresh();
        sim.planning = sim.plan_grids()?;
        Ok(sim)
    }

    /// Lays out the joint state, effectors, frames and sensors of `spec`.
    fn build(&mut self, spec: &Model) -> Result<(), SimError> {
        let model = spec.urdf();
        let mount = *spec.mount();
        let mounted = mount != Isometry3::identity();
        let mut index: BTreeMap<String, usize> = BTreeMap::new();
        let mut frame_of: BTreeMap<String, usize> = BTreeMap::new();
        let mut frame = |sim: &mut Self, link: &str| -> Result<usize, SimError> {
            if let Some(&i) = frame_of.get(link) {
                return Ok(i);
            }
            let chain = model.chain(link)?;
            let chain = if mounted {
                chain.mounted(&mount)
            } else {
                chain
            };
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
            sim.frames.push(Frame::new(chain, joints));
            frame_of.insert(link.to_string(), sim.frames.len() - 1);
            Ok(sim.frames.len() - 1)
        };
        // Every link a sensor uses, then every leaf, so every moving joint has a place.
        let mut links: Vec<&str> = Vec::new();
        for s in spec.sensors() {
            match s {
                SensorSpec::Position { link, .. } | SensorSpec::Camera { link, .. } => {
                    links.push(link)
                }
                SensorSpec::Contact { tips, .. } => links.extend(tips.iter().map(String::as_str)),
                _ => {}
            }
        }
        for e in spec.effectors() {
            for b in &e.bodies {
                links.extend([b.from.as_str(), b.to.as_str()]);
            }
        }
        for link in &links {
            frame(self, link)?;
        }
        let leaves: Vec<String> = model.leaves().into_iter().map(str::to_string).collect();
        for leaf in &leaves {
            frame(self, leaf)?;
        }
        for e in spec.effectors() {
            let joints = e
                .joints
                .iter()
                .map(|j| {
                    index
                        .get(j)
                        .copied()
                        .ok_or_else(|| SimError::Joint(j.to_string()))
                })
                .collect::<Result<Vec<_>, _>>()?;
            if let Some((base, tip)) = &e.chain {
                let chain = model.chain_between(base, tip)?;
                self.chains.push((name(&e.name), Arc::new(chain)));
            }
            for (&j, &h) in joints.iter().zip(&e.home) {
                let q = self.joints[j].range.clamp(h);
                self.joints[j].q = q;
                self.joints[j].target = q;
            }
            self.effectors.push(Effector {
                name: name(&e.name),
                ty: SignalType::configuration(
                    e.space
                        .clone()
                        .unwrap_or_else(|| format!("{}.{}", spec.name(), e.name)),
                    joints.len(),
                ),
                joints,
                gain: e.gain,
                max_velocity: e.max_velocity,
                last_command: None,
                holding: true,
            });
            let effector = self.effectors.len() - 1;
            for b in &e.bodies {
                let (from, to) = (frame_of[&b.from], frame_of[&b.to]);
                self.solids
                    .push(body::Solid::new(effector, from, to, b.radius));
            }
        }
        for s in 0..self.solids.len() {
            let (from, to) = (self.solids[s].from, self.solids[s].to);
            let mut movers = self.moved_by(from);
            movers.extend(self.moved_by(to));
            movers.sort_unstable();
            movers.dedup();
            self.solids[s].movers = movers;
            self.solid_frames.extend([from, to]);
        }
        self.solid_frames.sort_unstable();
        self.solid_frames.dedup();
        let hues = self.hues();
        for s in spec.sensors() {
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
                    let f = frame_of[link];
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
                        ty: SignalType::Contact { points: tips.len() },
                        source: Source::Contact {
                            hand: h,
                            tips: std::array::from_fn(|i| tips.get(i).map_or(0, |t| frame_of[t])),
                            count: tips.len(),
                        },
                        maps: vec![h],
                    });
                }
                SensorSpec::Camera { name: n, link } => {
                    let f = frame_of[link];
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
                                left: frame_of[&camera_link(spec, left)?],
                                right: frame_of[&camera_link(spec, right)?],
                                hue,
                            },
                            maps: Vec::new(),
                        });
                    }
                }
                SensorSpec::Collision { effector } => {
                    let e = self.effector_index(effector)?;
                    let count = self.solids.iter().filter(|s| s.effector == e).count();
                    self.sensors.push(Sensor {
                        name: name(&format!("{effector}.collision")),
                        role: Role::Feedback,
                        ty: SignalType::Contact { points: count },
                        source: Source::Collision(e),
                        maps: Vec::new(),
                    });
                }
                SensorSpec::Depth { camera } => {
                    let link = camera_link(spec, camera)?;
                    for &hue in &hues {
                        self.sensors.push(Sensor {
                            name: name(&format!("depth.{hue}")),
                            role: Role::Reference,
                            ty: SignalType::Position,
                            source: Source::Depth {
                                frame: frame_of[&link],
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

    /// The robot simulated.
    pub fn model(&self) -> &Model {
        &self.model
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// Moves a body of the world (to place objects between episodes or in tests). The planning
    /// grids follow the obstacles from the next refresh on.
    pub fn world_mut(&mut self) -> &mut World {
        self.world_changed = true;
        self.world_epoch += 1;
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

    /// Advances time by `n` steps, then reads every sensor (once, after the last: what a law
    /// cycling every `n` steps sees).
    pub fn step(&mut self, n: u64) {
        for _ in 0..n {
            self.step_once();
        }
        if n > 0 {
            self.read_all();
        }
    }

    fn step_once(&mut self) {
        let dt = self.config.dt;
        let now = self.time();
        if !self.solids.is_empty() {
            self.before.clear();
            self.before.extend(self.joints.iter().map(|j| j.q));
        }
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
        if self.world_changed {
            self.world_moved();
        }
        if !self.solids.is_empty() {
            // The solids' frames first: a slide or a refusal moves joints again.
            self.compute_solid_frames();
            self.stop_at_obstacles();
        }
        self.compute_frames();
    }

    /// What follows a change to the world: the grids rasterized again, the solids' depths
    /// measured again (the frames are where the last step left them).
    fn world_moved(&mut self) {
        self.replan_grids();
        self.settle_solids();
    }

    /// Recomputes every frame, measures the solids where they now are (the robot was placed,
    /// not moved) and reads every sensor.
    fn refresh(&mut self) {
        if self.world_changed {
            self.replan_grids();
        }
        self.compute_frames();
        self.settle_solids();
        self.read_all();
    }

    /// Reads every sensor where the frames are.
    fn read_all(&mut self) {
        self.seen.clear();
        // The noise of this step's readings: the seed's stream numbered by the step, from its
        // start (whether or not the steps before were read).
        self.rng.set_stream(self.steps);
        self.rng.set_word_pos(0);
        // Into the readings of the step before: the same values, nothing allocated where
        // their shapes did not change.
        let mut readings = std::mem::take(&mut self.readings);
        readings.resize_with(self.sensors.len(), || Sensed {
            value: None,
            jacobians: Vec::new(),
        });
        for (i, reading) in readings.iter_mut().enumerate() {
            self.read_into(i, reading);
        }
        self.readings = readings;
    }
}

/// The link of the camera named `camera`.
fn camera_link(spec: &Model, camera: &str) -> Result<String, SimError> {
    spec.sensors()
        .iter()
        .find_map(|s| match s {
            SensorSpec::Camera { name, link } if name == camera => Some(link.clone()),
            _ => None,
        })
        .ok_or_else(|| SimError::Config(format!("no camera `{camera}`")))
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

mod body;
mod frames;
mod planning;
mod robot;
mod scene;
mod sensing;

#[cfg(test)]
mod tests;
