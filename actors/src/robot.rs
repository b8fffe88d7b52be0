//! Robots as services: a [`Robot`] (simulated or real) is served as one sensor or effector
//! service per typed resource, references as settable sensors, and the potentials as a catalogue.
//!
//! | URI                          | contract       | get                  | replace / update        |
//! |------------------------------|----------------|----------------------|-------------------------|
//! | `cb/<node>/sensor/<name>`    | `cb.sensor`    | [`SensorState`]      | refused (read-only)     |
//! | `cb/<node>/effector/<name>`  | `cb.effector`  | [`EffectorStatus`]   | [`Command`]             |
//! | `cb/<node>/reference/<name>` | `cb.reference` | [`SensorState`]      | [`SetReference`]        |
//! | `cb/<node>/potential/<name>` | `cb.potential` | [`PotentialInfo`]    | refused                 |
//!
//! A robot's own reference resources (the stereo head's triangulated hue positions) are served as
//! `reference` services that the robot fills; [`ReferenceService`] is one a client sets. The
//! robot is shared with whatever steps it (the simulator's clock) behind a mutex that no service
//! holds across an await.

use std::sync::{Arc, Mutex, PoisonError};

use cb_runtime::node::{Node, NodeError, Service, ServiceError, ServiceHandle};
use cb_runtime::wire::Contract;
use cb_services::math::DMatrix;
use cb_services::{PotentialKind, ResourceName, ResourceSet, Role, Signal, SignalType};
use serde_json::Value;

use crate::contract::{
    self, Command, EffectorStatus, JacobianBlock, Matrix, PotentialInfo, SensorState, ServiceKind,
    SetReference,
};

/// What a sensor reads now.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensed {
    /// `None` when the stimulus is absent (out of view, occluded) or the data is lost.
    pub value: Option<Signal>,
    /// The Jacobians with respect to the effectors it maps to, when they can be had.
    pub jacobians: Vec<(ResourceName, DMatrix<f64>)>,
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
    /// The state of an effector; `None` if the robot has no such effector.
    fn effector(&self, name: &ResourceName) -> Option<EffectorStatus>;
    /// Sets an effector's position target (clamped to its ranges); an error names what is wrong.
    fn command(&mut self, effector: &ResourceName, position: &[f64]) -> Result<(), CommandError>;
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
/// async code serves [`ReferenceService::holding`] with `serve_async`).
pub fn serve_reference(
    node: &Node,
    name: &str,
    signal: Signal,
) -> Result<ServiceHandle, NodeError> {
    node.serve(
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
            "a Cartesian position with a planned field",
            "phi = -ln(1 - u): a collision-free harmonic-function path",
        ),
        _ => ("see the cb-services documentation", ""),
    };
    PotentialInfo {
        potential: p,
        accepts: accepts.into(),
        needs_reference: p == PotentialKind::Hooke,
        description: description.into(),
    }
}

/// Serves the catalogue of potentials on `node` (`cb/<node>/potential/<name>`).
pub fn serve_potentials(node: &Node) -> Result<Vec<ServiceHandle>, NodeError> {
    PotentialKind::ALL
        .into_iter()
        .map(|p| {
            node.serve(
                ServiceKind::Potential.as_str(),
                p.name(),
                PotentialService(potential_info(p)),
            )
        })
        .collect()
}

/// A robot's services; dropping this withdraws them.
#[derive(Debug)]
pub struct RobotServices {
    pub handles: Vec<ServiceHandle>,
}

/// Serves every resource of `robot` on `node`, and the potentials' catalogue.
pub fn serve_robot<R: Robot>(node: &Node, robot: &Shared<R>) -> Result<RobotServices, NodeError> {
    let resources = lock(robot).resources();
    let mut handles = serve_potentials(node)?;
    for r in resources.resources() {
        let name = r.name.clone();
        let maps = resources
            .resources()
            .iter()
            .filter(|e| e.role == Role::Effector && resources.maps(&name, &e.name))
            .map(|e| e.name.to_string())
            .collect::<Vec<_>>();
        let handle = match r.role {
            Role::Effector => node.serve(
                ServiceKind::Effector.as_str(),
                name.as_str(),
                EffectorService {
                    robot: Arc::clone(robot),
                    name: name.clone(),
                    ty: r.ty.clone(),
                },
            )?,
            Role::Feedback | Role::Reference => {
                let (kind, contract) = if r.role == Role::Feedback {
                    (ServiceKind::Sensor, contract::names::SENSOR)
                } else {
                    (ServiceKind::Reference, contract::names::REFERENCE)
                };
                node.serve(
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
    Ok(RobotServices { handles })
}
