//! Robots as services: a [`Robot`] (simulated or real) is served as one sensor or effector
//! service per typed resource, references as settable sensors, and the potentials as a catalogue.
//!
//! | URI                          | contract       | get                  | replace / update        |
//! |------------------------------|----------------|----------------------|-------------------------|
//! | `cb/<node>/sensor/<name>`    | `cb.sensor`    | [`SensorState`]      | refused (read-only)     |
//! | `cb/<node>/effector/<name>`  | `cb.effector`  | [`EffectorStatus`]   | [`Command`]             |
//! | `cb/<node>/reference/<name>` | `cb.reference` | [`SensorState`]      | [`SetReference`]        |
//! | `cb/<node>/potential/<name>` | `cb.potential` | [`PotentialInfo`]    | refused                 |
//! | `cb/<node>/robot/<robot>`    | `cb.robot`     | [`RobotInfo`]        | refused                 |
//!
//! **Frames.** Whatever steps the robot calls [`FrameFeed::publish`] after each control step:
//! one [`RobotFrame`] (its clock, every sensor and reference with its Jacobians, every
//! effector's state) on `cb/<node>/robot/<robot>/@frame`, shared as it is with laws in the same
//! node and encoded once for laws elsewhere: packed ([`crate::packing`]) on
//! `cb/<node>/robot/<robot>/@frame/packed`, which laws read, and as JSON ([`FrameState`](crate::contract::FrameState)) for
//! clients, each only while someone elsewhere subscribes to it. Each effector also takes position
//! commands put on `cb/<node>/effector/<name>/@command` ([`Command`]); a command it refuses is
//! counted and logged, as a put has no reply.
//!
//! A robot's own reference resources (the stereo head's triangulated hue positions) are served as
//! `reference` services that the robot fills; [`ReferenceService`] is one a client sets. The
//! robot is shared with whatever steps it (the simulator's clock) behind a mutex that no service
//! holds across an await.

use std::sync::{Arc, Mutex, PoisonError};

use cb_runtime::node::{
    CommandInbox, Node, NodeError, Refused, Service, ServiceError, ServiceHandle,
};
use cb_runtime::wire::{Contract, Uri};
use cb_services::Chain;
use cb_services::math::DMatrix;
use cb_services::world::Occupancy;
use cb_services::{PotentialKind, ResourceName, ResourceSet, Role, Signal, SignalType};
use serde_json::Value;

use crate::contract::{
    self, Command, EffectorStatus, JacobianBlock, Matrix, MoveBody, PotentialInfo, RobotInfo,
    SensorState, ServiceKind, SetReference,
};

mod frame;

use frame::Layout;
pub use frame::{FrameFeed, RobotFrame, SensorReading};

/// What a sensor reads now.
#[derive(Debug, Default, PartialEq)]
pub struct Sensed {
    /// `None` when the stimulus is absent (out of view, occluded) or the data is lost.
    pub value: Option<Signal>,
    /// The Jacobians with respect to the effectors it maps to, when they can be had.
    pub jacobians: Vec<(ResourceName, DMatrix<f64>)>,
}

impl Clone for Sensed {
    fn clone(&self) -> Self {
        Self {
            value: self.value.clone(),
            jacobians: self.jacobians.clone(),
        }
    }

    /// Copies `source` into this reading's own storage (a frame's reading of the step before):
    /// nothing allocated where the value's type, the effectors and the Jacobians' shapes are
    /// the same.
    fn clone_from(&mut self, source: &Self) {
        match (&mut self.value, &source.value) {
            (Some(value), Some(from)) => value.clone_from(from),
            (value, from) => *value = from.clone(),
        }
        self.jacobians.truncate(source.jacobians.len());
        for (k, (effector, j)) in source.jacobians.iter().enumerate() {
            let Some((to_effector, to)) = self.jacobians.get_mut(k) else {
                self.jacobians.push((effector.clone(), j.clone()));
                continue;
            };
            if to_effector != effector {
                to_effector.clone_from(effector);
            }
            if to.shape() == j.shape() {
                to.copy_from(j);
            } else {
                *to = j.clone();
            }
        }
    }
}

/// A robot the actor layer can serve: typed resources under local names (single URI segments,
/// like `right_arm.joints`), their current values, and position commands to its effectors.
pub trait Robot: Send + 'static {
    /// The typed resources (feedback sensors, the robot's own references, effectors) with their
    /// declared Jacobian mappings. Fixed for the robot's life.
    fn resources(&self) -> ResourceSet;
    /// The robot's clock, seconds.
    fn time(&self) -> f64;
    /// The current reading of a sensor or reference; `None` if the robot has no such resource.
    fn sense(&self, sensor: &ResourceName) -> Option<Sensed>;
    /// [`sense`](Self::sense) into `out` (the reading of the frame before, which a robot that
    /// keeps its readings overwrites in place, allocating nothing); `false`, and `out` as it
    /// was, if the robot has no such resource. The default reads afresh.
    fn sense_into(&self, sensor: &ResourceName, out: &mut Sensed) -> bool {
        self.sense(sensor).map(|reading| *out = reading).is_some()
    }
    /// The state of an effector; `None` if the robot has no such effector.
    fn effector(&self, name: &ResourceName) -> Option<EffectorStatus>;
    /// [`effector`](Self::effector) into `out` (the state of the frame before), as
    /// [`sense_into`](Self::sense_into) is to `sense`.
    fn effector_into(&self, name: &ResourceName, out: &mut EffectorStatus) -> bool {
        self.effector(name).map(|status| *out = status).is_some()
    }
    /// Sets an effector's position target (clamped to its ranges); an error names what is wrong.
    fn command(&mut self, effector: &ResourceName, position: &[f64]) -> Result<(), CommandError>;
    /// A picture of the robot in its world for viewers (the robot service's `scene`); `None`
    /// (the default) for a robot that has none.
    fn scene(&self) -> Option<crate::contract::Scene> {
        None
    }
    /// Its kinematics for the robot service (`kinematics`): fixed for the robot's life; `None`
    /// (the default) for a robot that gives none.
    fn kinematics(&self) -> Option<crate::contract::RobotKinematics> {
        None
    }
    /// The kinematic chain an effector drives, for in-process plants ([`crate::law::Snapshot::of_robot`]);
    /// the one [`kinematics`](Self::kinematics) describes. `None` (the default) when it has none.
    fn chain(&self, _effector: &ResourceName) -> Option<Arc<Chain>> {
        None
    }
    /// The occupancy of the robot's world over a position sensor's space, on which harmonic
    /// controllers with a goal plan (for in-process plants, and the robot service's
    /// `planning`); the same `Arc` while the world's obstacles stay put. `None` (the default)
    /// when it has none.
    fn occupancy(&self, _sensor: &ResourceName) -> Option<Arc<Occupancy>> {
        None
    }
    /// How many times the [`occupancy`](Self::occupancy) grids have changed since the robot
    /// started (the world's obstacles moved, came or went). Every frame carries it, so a law
    /// in another process fetches the grids again when it moves. 0 (the default) for a robot
    /// whose grids never change.
    fn planning_revision(&self) -> u64 {
        0
    }
    /// Moves a body of the robot's world (an obstacle or an object) to `position`, turned as it
    /// was: a client's change to the world (the robot service's `update`). What follows from
    /// it (grids rasterized again, a new [`planning_revision`](Self::planning_revision)) shows
    /// from the next step on. An error says what is wrong; the default refuses, for a robot
    /// whose world a client cannot change.
    fn move_body(&mut self, _body: &str, _position: [f64; 3]) -> Result<(), String> {
        Err("this robot has no world a client can change".into())
    }
}

/// Why a robot refused a position command.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CommandError {
    #[error("no effector `{0}`")]
    NoEffector(ResourceName),
    #[error("effector `{effector}` has {expected} joints, got {got} values")]
    Dimension {
        effector: ResourceName,
        expected: usize,
        got: usize,
    },
    #[error("value {index} for `{effector}` is not finite")]
    NotFinite {
        effector: ResourceName,
        index: usize,
    },
}

/// A robot shared between its services and what steps it.
pub type Shared<R> = Arc<Mutex<R>>;

fn lock<R>(robot: &Mutex<R>) -> std::sync::MutexGuard<'_, R> {
    robot.lock().unwrap_or_else(PoisonError::into_inner)
}

fn to_json(value: &impl serde::Serialize) -> Value {
    serde_json::to_value(value).expect("contract types serialize")
}

fn sensor_state(
    ty: &SignalType,
    sensed: Option<Sensed>,
    maps: &[String],
    time: f64,
) -> SensorState {
    let (value, jacobians) = match sensed {
        Some(s) => (
            s.value.map(|v| v.values().to_vec()),
            s.jacobians
                .iter()
                .map(|(e, j)| JacobianBlock {
                    effector: e.to_string(),
                    jacobian: Matrix::from_dmatrix(j),
                })
                .collect(),
        ),
        None => (None, Vec::new()),
    };
    SensorState {
        ty: ty.clone(),
        value,
        time: Some(time),
        maps: maps.to_vec(),
        jacobians,
    }
}

struct SensorService<R: Robot> {
    robot: Shared<R>,
    name: ResourceName,
    ty: SignalType,
    maps: Vec<String>,
    contract: &'static str,
}

impl<R: Robot> Service for SensorService<R> {
    fn contract(&self) -> Contract {
        contract::of(self.contract)
    }
    fn type_name(&self) -> String {
        self.ty.to_string()
    }
    fn get(&self) -> Value {
        let robot = lock(&self.robot);
        let state = sensor_state(&self.ty, robot.sense(&self.name), &self.maps, robot.time());
        to_json(&state)
    }
    fn replace(&mut self, _: Value) -> Result<(), ServiceError> {
        Err(ServiceError::invalid_state(format!(
            "`{}` is a sensor: it can be read, not set",
            self.name
        )))
    }
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        Err(owned_by_robot(&self.name))
    }
}

struct EffectorService<R: Robot> {
    robot: Shared<R>,
    name: ResourceName,
    ty: SignalType,
}

impl<R: Robot> Service for EffectorService<R> {
    fn contract(&self) -> Contract {
        contract::of(contract::names::EFFECTOR)
    }
    fn type_name(&self) -> String {
        self.ty.to_string()
    }
    fn get(&self) -> Value {
        match lock(&self.robot).effector(&self.name) {
            Some(status) => to_json(&status),
            None => Value::Null,
        }
    }
    fn replace(&mut self, state: Value) -> Result<(), ServiceError> {
        let command: Command = serde_json::from_value(state).map_err(|e| {
            ServiceError::invalid_state(format!("an effector takes {{\"command\": [...]}}: {e}"))
        })?;
        lock(&self.robot)
            .command(&self.name, &command.command)
            .map_err(ServiceError::invalid_state)
    }
    fn update(&mut self, patch: Value) -> Result<(), ServiceError> {
        self.replace(patch)
    }
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        Err(owned_by_robot(&self.name))
    }
}

/// Why a client may not drop a robot's own service: it lives as long as the robot.
fn owned_by_robot(name: &ResourceName) -> ServiceError {
    ServiceError::forbidden(format!(
        "`{name}` belongs to its robot: a client cannot drop it"
    ))
}

/// A reference a client sets: a typed value (or none) served at `cb/<node>/reference/<name>`.
#[derive(Debug)]
pub struct ReferenceService {
    ty: SignalType,
    value: Option<Signal>,
}

impl ReferenceService {
    pub fn new(ty: SignalType, value: Option<Signal>) -> Self {
        Self { ty, value }
    }

    /// A reference of `signal`'s type holding `signal`.
    pub fn holding(signal: Signal) -> Self {
        Self::new(signal.ty().clone(), Some(signal))
    }
}

/// Serves `signal` as a settable reference `cb/<node>/reference/<name>` (blocks until declared;
/// async code serves [`ReferenceService::holding`] with `serve_as_actor_async`).
pub fn serve_reference(
    node: &Node,
    name: &str,
    signal: Signal,
) -> Result<ServiceHandle, NodeError> {
    node.serve_as_actor(
        ServiceKind::Reference.as_str(),
        name,
        ReferenceService::holding(signal),
    )
}

impl Service for ReferenceService {
    fn contract(&self) -> Contract {
        contract::of(contract::names::REFERENCE)
    }
    fn type_name(&self) -> String {
        self.ty.to_string()
    }
    fn get(&self) -> Value {
        to_json(&SensorState {
            ty: self.ty.clone(),
            value: self.value.as_ref().map(|s| s.values().to_vec()),
            time: None,
            maps: Vec::new(),
            jacobians: Vec::new(),
        })
    }
    fn replace(&mut self, state: Value) -> Result<(), ServiceError> {
        let set: SetReference = serde_json::from_value(state).map_err(|e| {
            ServiceError::invalid_state(format!(
                "a reference takes {{\"value\": [...] or null}}: {e}"
            ))
        })?;
        self.value = match set.value {
            Some(v) => Some(Signal::new(self.ty.clone(), v).map_err(ServiceError::invalid_state)?),
            None => None,
        };
        Ok(())
    }
    fn update(&mut self, patch: Value) -> Result<(), ServiceError> {
        self.replace(patch)
    }
}

/// The potentials as services, so a client can list what it may compose.
#[derive(Debug)]
struct PotentialService(PotentialInfo);

impl Service for PotentialService {
    fn contract(&self) -> Contract {
        contract::of(contract::names::POTENTIAL)
    }
    fn type_name(&self) -> String {
        ServiceKind::Potential.as_str().into()
    }
    fn get(&self) -> Value {
        to_json(&self.0)
    }
    fn replace(&mut self, _: Value) -> Result<(), ServiceError> {
        Err(ServiceError::invalid_state(
            "a potential's description is read-only",
        ))
    }
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        Err(ServiceError::forbidden(
            "the potentials' catalogue belongs to the node: a client cannot drop it",
        ))
    }
}

/// What each potential accepts, for its service.
pub fn potential_info(p: PotentialKind) -> PotentialInfo {
    let (accepts, description) = match p {
        PotentialKind::Hooke => (
            "any signal type, against a reference of the same type",
            "phi = 1/2 e^T e, e = feedback - reference",
        ),
        PotentialKind::Manipulability => (
            "the configuration of a chain the effector drives",
            "phi = -sqrt(det(J J^T)): kinematic conditioning",
        ),
        PotentialKind::JointCentring => (
            "the configuration of the effector itself",
            "phi = 1/2 sum(((q - mid) / half_width)^2): joint-range centring",
        ),
        PotentialKind::Harmonic => (
            "a Cartesian position, with a goal position (planned over the robot's world) or a \
             field the plant gives",
            "phi = -ln(1 - u): a collision-free harmonic-function path",
        ),
        _ => ("see the cb-services documentation", ""),
    };
    PotentialInfo {
        potential: p,
        accepts: accepts.into(),
        needs_reference: p.needs_reference(),
        takes_reference: p.takes_reference(),
        description: description.into(),
    }
}

/// Serves the catalogue of potentials on `node` (`cb/<node>/potential/<name>`).
pub fn serve_potentials(node: &Node) -> Result<Vec<ServiceHandle>, NodeError> {
    PotentialKind::ALL
        .into_iter()
        .map(|p| {
            node.serve_as_actor(
                ServiceKind::Potential.as_str(),
                p.name(),
                PotentialService(potential_info(p)),
            )
        })
        .collect()
}

/// The robot service: where its frames are and what it has.
struct RobotService<R: Robot> {
    robot: Shared<R>,
    feed: Arc<FrameFeed>,
    sensors: Vec<String>,
    references: Vec<String>,
    effectors: Vec<String>,
    kinematics: Option<crate::contract::RobotKinematics>,
}

impl<R: Robot> Service for RobotService<R> {
    fn contract(&self) -> Contract {
        contract::of(contract::names::ROBOT)
    }
    fn type_name(&self) -> String {
        ServiceKind::Robot.as_str().into()
    }
    fn get(&self) -> Value {
        let (time, scene, planning, planning_revision) = {
            let robot = lock(&self.robot);
            (
                robot.time(),
                robot.scene(),
                planning(&*robot, &self.sensors),
                robot.planning_revision(),
            )
        };
        to_json(&RobotInfo {
            frame: self.feed.uri().frame_key(),
            packed: self.feed.uri().packed_frame_key(),
            frames: self.feed.published(),
            time,
            sensors: self.sensors.clone(),
            references: self.references.clone(),
            effectors: self.effectors.clone(),
            scene,
            kinematics: self.kinematics.clone(),
            planning,
            planning_revision,
        })
    }
    fn replace(&mut self, _: Value) -> Result<(), ServiceError> {
        Err(ServiceError::invalid_state(
            "a robot service cannot be replaced: command its effectors, or update it with \
             {\"move\": {\"body\": ..., \"position\": [x, y, z]}} to move a body of its world",
        ))
    }
    /// `{"move": {"body": ..., "position": [x, y, z]}}` moves a body of the robot's world.
    fn update(&mut self, patch: Value) -> Result<(), ServiceError> {
        let update: contract::RobotUpdate = serde_json::from_value(patch).map_err(|e| {
            ServiceError::invalid_state(format!(
                "a robot service takes {{\"move\": {{\"body\": ..., \"position\": [x, y, z]}}}}: {e}"
            ))
        })?;
        let MoveBody { body, position } = update.move_body;
        if !position.iter().all(|p| p.is_finite()) {
            return Err(ServiceError::invalid_state(format!(
                "`{body}` cannot move to {position:?}: not a finite position"
            )));
        }
        lock(&self.robot)
            .move_body(&body, position)
            .map_err(ServiceError::invalid_state)
    }
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        Err(ServiceError::forbidden(
            "a robot's service lives as long as the robot: a client cannot drop it",
        ))
    }
}

/// The planning grids of `sensors` on `robot`: one per occupancy they share.
fn planning(robot: &dyn Robot, sensors: &[String]) -> Vec<crate::contract::RobotPlanning> {
    let mut grids: Vec<(Arc<Occupancy>, Vec<String>)> = Vec::new();
    for name in sensors {
        let Some(o) = ResourceName::new(name.as_str())
            .ok()
            .and_then(|n| robot.occupancy(&n))
        else {
            continue;
        };
        match grids.iter_mut().find(|(g, _)| Arc::ptr_eq(g, &o)) {
            Some((_, names)) => names.push(name.clone()),
            None => grids.push((o, vec![name.clone()])),
        }
    }
    grids
        .into_iter()
        .map(|(o, names)| crate::contract::RobotPlanning::of(names, &o))
        .collect()
}

/// A robot's services; dropping this withdraws them and ends its frames.
#[derive(Debug)]
pub struct RobotServices {
    pub handles: Vec<ServiceHandle>,
    inboxes: Vec<CommandInbox>,
    feed: Arc<FrameFeed>,
}

impl RobotServices {
    /// The robot's frame feed, for whatever steps it.
    pub fn feed(&self) -> &Arc<FrameFeed> {
        &self.feed
    }

    /// Commands put to the effectors that they refused (not decoded, wrong length, not finite).
    pub fn refused_commands(&self) -> u64 {
        self.inboxes.iter().map(CommandInbox::refused).sum()
    }
}

/// Serves every resource of `robot` on `node`, the robot itself as `cb/<node>/robot/<name>`
/// with its frame stream, each effector's command inbox, and the potentials' catalogue.
pub fn serve_robot<R: Robot>(
    node: &Node,
    name: &str,
    robot: &Shared<R>,
) -> Result<RobotServices, NodeError> {
    let resources = lock(robot).resources();
    let layout = Layout::of(&resources);
    let mut handles = serve_potentials(node)?;
    let mut inboxes = Vec::new();
    for r in resources.resources() {
        let name = r.name.clone();
        let maps = resources
            .resources()
            .iter()
            .filter(|e| e.role == Role::Effector && resources.maps(&name, &e.name))
            .map(|e| e.name.to_string())
            .collect::<Vec<_>>();
        let handle = match r.role {
            Role::Effector => {
                let handle = node.serve_as_actor(
                    ServiceKind::Effector.as_str(),
                    name.as_str(),
                    EffectorService {
                        robot: Arc::clone(robot),
                        name: name.clone(),
                        ty: r.ty.clone(),
                    },
                )?;
                let (shared, effector) = (Arc::clone(robot), name.clone());
                inboxes.push(node.receive_commands(handle.uri(), move |c: Command| {
                    lock(&shared)
                        .command(&effector, &c.command)
                        .map_err(Refused::new)
                })?);
                handle
            }
            Role::Feedback | Role::Reference => {
                let (kind, contract) = if r.role == Role::Feedback {
                    (ServiceKind::Sensor, contract::names::SENSOR)
                } else {
                    (ServiceKind::Reference, contract::names::REFERENCE)
                };
                node.serve_as_actor(
                    kind.as_str(),
                    name.as_str(),
                    SensorService {
                        robot: Arc::clone(robot),
                        name: name.clone(),
                        ty: r.ty.clone(),
                        maps,
                        contract,
                    },
                )?
            }
        };
        handles.push(handle);
    }
    let uri = Uri::new(node.name().as_str(), ServiceKind::Robot.as_str(), name)?;
    let of_role = |role: Role| {
        resources
            .resources()
            .iter()
            .filter(|r| r.role == role)
            .map(|r| r.name.to_string())
            .collect::<Vec<_>>()
    };
    let (sensors, references) = (of_role(Role::Feedback), of_role(Role::Reference));
    let effectors = of_role(Role::Effector);
    let kinematics = lock(robot).kinematics();
    let reader = Arc::clone(robot);
    let feed = Arc::new(FrameFeed::new(
        Box::new(move |frame| frame.read_again(&*lock(&reader), &layout)),
        node.publish_frames(&uri)?,
    ));
    handles.push(node.serve_as_actor(
        ServiceKind::Robot.as_str(),
        name,
        RobotService {
            robot: Arc::clone(robot),
            feed: Arc::clone(&feed),
            sensors,
            references,
            effectors,
            kinematics,
        },
    )?);
    Ok(RobotServices {
        handles,
        inboxes,
        feed,
    })
}
