//! A cycle's view of the robot, as the law's plant.

use std::collections::BTreeMap;

use cb_services::control::EffectorState;
use cb_services::kinematics::JointRange;
use cb_services::math::DMatrix;
use cb_services::{Plant, ResourceName, ResourceSet, Role, Signal};

use super::runner::effector_state;

/// A cycle's view of the robot: signals, Jacobians and effector states, as the law's [`Plant`].
/// The runner gathers it from services; [`Snapshot::of_robot`] reads it straight from a robot
/// in this process (the direct path, for benchmarks and fast loops).
#[derive(Debug, Default)]
pub struct Snapshot {
    pub(super) signals: BTreeMap<ResourceName, Signal>,
    pub(super) jacobians: BTreeMap<(ResourceName, ResourceName), DMatrix<f64>>,
    pub(super) effectors: BTreeMap<ResourceName, (Vec<f64>, Vec<JointRange>)>,
}

impl Snapshot {
    /// Adds (or replaces) a signal, for references that live with the caller rather than the
    /// robot.
    pub fn insert_signal(&mut self, name: ResourceName, signal: Signal) {
        self.signals.insert(name, signal);
    }

    /// The current state of every resource in `resources` on `robot`, under the robot's own
    /// (local) names; a resource the robot does not have is left out (it reads as absent).
    pub fn of_robot(robot: &dyn crate::Robot, resources: &ResourceSet) -> Self {
        let mut snapshot = Self::default();
        for r in resources.resources() {
            if r.role == Role::Effector {
                if let Some(e) = robot.effector(&r.name)
                    && let Ok(state) = effector_state(&e)
                {
                    snapshot.effectors.insert(r.name.clone(), state);
                }
                continue;
            }
            let Some(sensed) = robot.sense(&r.name) else {
                continue;
            };
            if let Some(value) = sensed.value {
                snapshot.signals.insert(r.name.clone(), value);
            }
            for (effector, j) in sensed.jacobians {
                snapshot.jacobians.insert((r.name.clone(), effector), j);
            }
        }
        snapshot
    }
}

impl Plant for Snapshot {
    fn signal(&self, name: &ResourceName) -> Option<&Signal> {
        self.signals.get(name)
    }
    fn jacobian(&self, signal: &ResourceName, effector: &ResourceName) -> Option<DMatrix<f64>> {
        self.jacobians
            .get(&(signal.clone(), effector.clone()))
            .cloned()
    }
    fn effector(&self, name: &ResourceName) -> Option<EffectorState<'_>> {
        self.effectors.get(name).map(|(p, r)| EffectorState {
            position: p,
            ranges: r,
        })
    }
}
