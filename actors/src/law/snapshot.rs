//! A cycle's view of the robot, as the law's plant.

use std::collections::BTreeMap;
use std::sync::Arc;

use cb_services::control::{EffectorState, JacobianView};
use cb_services::kinematics::JointRange;
use cb_services::math::DMatrix;
use cb_services::world::Occupancy;
use cb_services::{Chain, Plant, ResourceName, ResourceSet, Role, Signal, SignalType};

use super::runner::effector_state;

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
}

impl Snapshot {
    /// Adds (or replaces) a signal, for references that live with the caller rather than the
    /// robot.
    pub fn insert_signal(&mut self, name: ResourceName, signal: Signal) {
        self.signals.insert(name, signal);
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
        let mut chains = BTreeMap::new();
        let mut occupancy = BTreeMap::new();
        for r in resources.resources() {
            if r.role == Role::Effector {
                if let Some(e) = robot.effector(&r.name)
                    && let Ok(state) = effector_state(&e)
                {
                    snapshot.effectors.insert(r.name.clone(), state);
                }
                if let Some(chain) = robot.chain(&r.name) {
                    chains.insert(r.name.clone(), chain);
                }
                continue;
            }
            // Only a position plans (the harmonic potential's feedback).
            if r.ty == SignalType::Position
                && let Some(o) = robot.occupancy(&r.name)
            {
                occupancy.insert(r.name.clone(), o);
            }
            let Some(sensed) = robot.sense(&r.name) else {
                continue;
            };
            if let Some(value) = sensed.value {
                snapshot.signals.insert(r.name.clone(), value);
            }
            for (effector, j) in sensed.jacobians {
                snapshot.insert_jacobian(r.name.clone(), effector, j);
            }
        }
        snapshot.chains = Arc::new(chains);
        snapshot.occupancy = Arc::new(occupancy);
        snapshot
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
