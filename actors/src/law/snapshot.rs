//! A cycle's view of the robot, as the law's plant.

use std::collections::BTreeMap;
use std::sync::Arc;

use cb_services::control::{EffectorState, JacobianView};
use cb_services::kinematics::JointRange;
use cb_services::math::DMatrix;
use cb_services::world::Occupancy;
use cb_services::{Chain, Plant, ResourceName, ResourceSet, Role, Signal, SignalType};

use super::read::effector_state_into;
use crate::contract::EffectorStatus;
use crate::robot::Sensed;

/// A cycle's view of the robot: signals, Jacobians and effector states, as the law's [`Plant`].
/// The runner gathers it from services; [`Snapshot::of_robot`] reads it straight from a robot
/// in this process (the direct path, for benchmarks and fast loops).
#[derive(Debug, Default)]
pub struct Snapshot {
    pub(super) signals: BTreeMap<ResourceName, Signal>,
    /// By sensor, then by effector (so a lookup borrows the names instead of cloning them).
    pub(super) jacobians: BTreeMap<ResourceName, BTreeMap<ResourceName, DMatrix<f64>>>,
    pub(super) effectors: BTreeMap<ResourceName, (Vec<f64>, Vec<JointRange>)>,
    /// The chains the robots' effectors drive, fixed for the law's binding.
    pub(super) chains: Arc<BTreeMap<ResourceName, Arc<Chain>>>,
    /// The occupancy of the robots' worlds over their position sensors' spaces, by sensor.
    pub(super) occupancy: Arc<BTreeMap<ResourceName, Arc<Occupancy>>>,
    /// What [`read_robot`](Self::read_robot) reads each resource into (kept from cycle to cycle).
    pub(super) reading: Sensed,
    pub(super) status: Option<EffectorStatus>,
}

impl Snapshot {
    /// Adds (or replaces) a signal, for references that live with the caller rather than the
    /// robot.
    pub fn insert_signal(&mut self, name: ResourceName, signal: Signal) {
        self.signals.insert(name, signal);
    }

    /// [`insert_signal`](Self::insert_signal) of a copy of `signal`, written into the signal of
    /// that name if there is one (nothing allocated when it has the same type).
    pub fn set_signal(&mut self, name: &ResourceName, signal: &Signal) {
        write_signal(&mut self.signals, name, signal);
    }

    /// Adds (or replaces) `d(signal)/d(effector)`.
    pub(super) fn insert_jacobian(
        &mut self,
        signal: ResourceName,
        effector: ResourceName,
        j: DMatrix<f64>,
    ) {
        self.jacobians
            .entry(signal)
            .or_default()
            .insert(effector, j);
    }

    /// The current state of every resource in `resources` on `robot`, under the robot's own
    /// (local) names; a resource the robot does not have is left out (it reads as absent).
    pub fn of_robot(robot: &dyn crate::Robot, resources: &ResourceSet) -> Self {
        let mut snapshot = Self::default();
        snapshot.read_robot(robot, resources);
        snapshot
    }

    /// [`of_robot`](Self::of_robot) into this snapshot, which is empty or was read from the
    /// same robot and resources before (the signals [`set_signal`](Self::set_signal) added stay,
    /// as they would be added again): the same snapshot, with every value, Jacobian and
    /// effector state written where it was, so a robot that keeps its readings
    /// ([`Robot::sense_into`](crate::Robot::sense_into)) allocates nothing once each reading's
    /// shape has been seen. For a loop that reads the same robot every cycle.
    pub fn read_robot(&mut self, robot: &dyn crate::Robot, resources: &ResourceSet) {
        for r in resources.resources() {
            if r.role == Role::Effector {
                self.read_effector(robot, &r.name);
                continue;
            }
            if !robot.sense_into(&r.name, &mut self.reading) {
                self.signals.remove(&r.name);
                self.jacobians.remove(&r.name);
                continue;
            }
            match &self.reading.value {
                Some(value) => write_signal(&mut self.signals, &r.name, value),
                None => {
                    self.signals.remove(&r.name);
                }
            }
            let jacobians = &self.reading.jacobians;
            if jacobians.is_empty() {
                self.jacobians.remove(&r.name);
                continue;
            }
            // Looked up before inserting: an entry by key would clone the name every cycle.
            let by_effector = match self.jacobians.get_mut(&r.name) {
                Some(by_effector) => by_effector,
                None => self.jacobians.entry(r.name.clone()).or_default(),
            };
            let same_effectors = by_effector.len() == jacobians.len()
                && jacobians.iter().all(|(e, _)| by_effector.contains_key(e));
            if !same_effectors {
                by_effector.clear();
            }
            for (effector, j) in jacobians {
                match by_effector.get_mut(effector) {
                    Some(to) if to.shape() == j.shape() => to.copy_from(j),
                    Some(to) => *to = j.clone(),
                    None => {
                        by_effector.insert(effector.clone(), j.clone());
                    }
                }
            }
        }
        self.read_worlds(robot, resources);
    }

    /// An effector's state into its entry (left out if its ranges do not convert, as
    /// [`of_robot`](Self::of_robot) leaves it out).
    fn read_effector(&mut self, robot: &dyn crate::Robot, name: &ResourceName) {
        let read = match &mut self.status {
            Some(status) => robot.effector_into(name, status),
            None => {
                self.status = robot.effector(name);
                self.status.is_some()
            }
        };
        let status = self.status.as_ref().filter(|_| read);
        let Some(status) = status else {
            self.effectors.remove(name);
            return;
        };
        let state = match self.effectors.get_mut(name) {
            Some(state) => state,
            None => self.effectors.entry(name.clone()).or_default(),
        };
        if effector_state_into(status, state).is_err() {
            self.effectors.remove(name);
        }
    }

    /// The chains and occupancy of `robot`'s resources, kept while they are the same `Arc`s.
    fn read_worlds(&mut self, robot: &dyn crate::Robot, resources: &ResourceSet) {
        let (mut chains, mut worlds) = (0, 0);
        let mut same = true;
        for r in resources.resources() {
            if r.role == Role::Effector {
                let chain = robot.chain(&r.name);
                chains += usize::from(chain.is_some());
                same &= same_arc(chain.as_ref(), self.chains.get(&r.name));
            } else if r.ty == SignalType::Position {
                let world = robot.occupancy(&r.name);
                worlds += usize::from(world.is_some());
                same &= same_arc(world.as_ref(), self.occupancy.get(&r.name));
            }
        }
        if same && chains == self.chains.len() && worlds == self.occupancy.len() {
            return;
        }
        let mut chains = BTreeMap::new();
        let mut occupancy = BTreeMap::new();
        for r in resources.resources() {
            if r.role == Role::Effector {
                if let Some(chain) = robot.chain(&r.name) {
                    chains.insert(r.name.clone(), chain);
                }
            } else if r.ty == SignalType::Position
                && let Some(o) = robot.occupancy(&r.name)
            {
                // Only a position plans (the harmonic potential's feedback).
                occupancy.insert(r.name.clone(), o);
            }
        }
        self.chains = Arc::new(chains);
        self.occupancy = Arc::new(occupancy);
    }
}

/// A copy of `signal` as `name`'s, written into the one there if there is one.
fn write_signal(
    signals: &mut BTreeMap<ResourceName, Signal>,
    name: &ResourceName,
    signal: &Signal,
) {
    match signals.get_mut(name) {
        Some(s) => s.clone_from(signal),
        None => {
            signals.insert(name.clone(), signal.clone());
        }
    }
}

/// Whether both are the same `Arc`, or both are absent.
fn same_arc<T>(a: Option<&Arc<T>>, b: Option<&Arc<T>>) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => Arc::ptr_eq(a, b),
        (a, b) => a.is_none() && b.is_none(),
    }
}

impl Plant for Snapshot {
    fn signal(&self, name: &ResourceName) -> Option<&Signal> {
        self.signals.get(name)
    }
    fn jacobian(&self, signal: &ResourceName, effector: &ResourceName) -> Option<JacobianView<'_>> {
        self.jacobians.get(signal)?.get(effector).map(|j| j.into())
    }
    fn effector(&self, name: &ResourceName) -> Option<EffectorState<'_>> {
        self.effectors.get(name).map(|(p, r)| EffectorState {
            position: p,
            ranges: r,
        })
    }
    fn chain(&self, effector: &ResourceName) -> Option<&Chain> {
        self.chains.get(effector).map(|c| &**c)
    }
    fn occupancy(&self, feedback: &ResourceName) -> Option<&Arc<Occupancy>> {
        self.occupancy.get(feedback)
    }
}
