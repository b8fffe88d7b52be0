//! What a cycle reads of each resource, and how it goes into the cycle's snapshot: a reply
//! decoded ([`decode`]), a robot frame's part for one resource ([`from_frame`]), and each
//! copied into the [`Snapshot`] ([`take_framed`], [`take_sensor`], [`effector_state_into`]).

use std::collections::BTreeMap;
use std::sync::Arc;

use cb_services::kinematics::JointRange;
use cb_services::{ResourceName, Role, Signal};
use serde_json::Value;

use super::{Bound, Snapshot, Source};
use crate::contract::{self, EffectorStatus, SensorState};
use crate::robot::RobotFrame;

/// What reading one resource gave.
pub(super) enum Read {
    Sensor(SensorState),
    Effector(EffectorStatus),
    /// In the robot's latest frame, typed and shared.
    Framed(Arc<RobotFrame>),
    /// Lost: no answer, an error reply, a timeout, or a stale frame.
    Lost,
    /// An answer that breaks the contract.
    Broken(String),
}

/// A frame's part for one resource: `Framed` if the frame carries it, else lost (the robot had
/// no reading).
pub(super) fn from_frame(frame: &Arc<RobotFrame>, local: &ResourceName, role: Role) -> Read {
    let carried = match role {
        Role::Effector => frame.effectors.contains_key(local),
        Role::Feedback | Role::Reference => frame.sensors.contains_key(local),
    };
    if carried {
        Read::Framed(Arc::clone(frame))
    } else {
        Read::Lost
    }
}

/// Copies a resource's typed values out of a frame into the cycle's snapshot.
pub(super) fn take_framed(
    b: &Bound,
    frame: &RobotFrame,
    siblings: &mut BTreeMap<ResourceName, ResourceName>,
    snapshot: &mut Snapshot,
) -> Result<(), String> {
    let Source::Frame { local, .. } = &b.source else {
        return Ok(());
    };
    if b.role == Role::Effector {
        if let Some(e) = frame.effectors.get(local) {
            let state = effector_state(e).map_err(|e| e.to_string())?;
            snapshot.effectors.insert(b.name().clone(), state);
        }
        return Ok(());
    }
    let Some(reading) = frame.sensors.get(local) else {
        return Ok(());
    };
    let Some(value) = &reading.sensed.value else {
        return Ok(());
    };
    snapshot.signals.insert(b.name().clone(), value.clone());
    for (local, j) in &reading.sensed.jacobians {
        let effector = match siblings.get(local) {
            Some(name) => name.clone(),
            None => {
                let address = b.address.sibling(local.as_str());
                let name = address.map_err(|e| e.to_string())?.name().clone();
                siblings.insert(local.clone(), name.clone());
                name
            }
        };
        snapshot.insert_jacobian(b.name().clone(), effector, j.clone());
    }
    Ok(())
}

/// Copies a sensor's state, read by a request, into the cycle's snapshot.
pub(super) fn take_sensor(
    b: &Bound,
    s: SensorState,
    snapshot: &mut Snapshot,
) -> Result<(), String> {
    let Some(values) = s.value else {
        return Ok(());
    };
    let signal = Signal::new(s.ty, values).map_err(|e| e.to_string())?;
    snapshot.signals.insert(b.name().clone(), signal);
    for block in s.jacobians {
        let effector = b
            .address
            .sibling(&block.effector)
            .map_err(|e| e.to_string())?;
        let j = block.jacobian.to_dmatrix().map_err(|e| e.to_string())?;
        snapshot.insert_jacobian(b.name().clone(), effector.name().clone(), j);
    }
    Ok(())
}

pub(super) fn decode(role: Role, value: Value) -> Read {
    match role {
        Role::Effector => match serde_json::from_value::<EffectorStatus>(value) {
            Ok(e) => Read::Effector(e),
            Err(e) => Read::Broken(format!("not an effector state: {e}")),
        },
        Role::Feedback | Role::Reference => match serde_json::from_value::<SensorState>(value) {
            Ok(s) => Read::Sensor(s),
            Err(e) => Read::Broken(format!("not a sensor state: {e}")),
        },
    }
}

pub(super) fn effector_state(
    e: &EffectorStatus,
) -> Result<(Vec<f64>, Vec<JointRange>), contract::ShapeError> {
    let mut state = (Vec::new(), Vec::new());
    effector_state_into(e, &mut state)?;
    Ok(state)
}

/// [`effector_state`] written into `state` (its buffers kept); on an error `state` is left
/// part written.
pub(super) fn effector_state_into(
    e: &EffectorStatus,
    (position, ranges): &mut (Vec<f64>, Vec<JointRange>),
) -> Result<(), contract::ShapeError> {
    position.clone_from(&e.position);
    ranges.clear();
    for r in &e.ranges {
        ranges.push(r.to_range()?);
    }
    Ok(())
}
