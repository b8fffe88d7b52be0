//! A robot's frames as typed messages: what a frame holds ([`RobotFrame`], its wire form
//! [`FrameState`]), how it is read from the robot (in place, into a frame published before that
//! nothing holds any more) and published ([`FrameFeed`]); and a command's message.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use cb_runtime::node::{FramePublisher, Message, Refused, Unpacked};
use cb_runtime::wire::Uri;
use cb_services::{ResourceName, ResourceSet, Role, Signal, SignalType};

use super::{Robot, Sensed, lock, sensor_state};
use crate::contract::{Command, EffectorStatus, FrameState};

/// One sensor's or reference's reading in a frame, with its type and declared Jacobians.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorReading {
    pub ty: SignalType,
    /// The effectors its Jacobians are declared for.
    pub maps: Vec<ResourceName>,
    pub sensed: Sensed,
}

/// A robot's state at one control step, typed (see [`crate::robot`], Frames); its wire form is
/// [`FrameState`]. Names are the robot's own (local) ones.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RobotFrame {
    pub time: f64,
    pub sensors: BTreeMap<ResourceName, SensorReading>,
    pub effectors: BTreeMap<ResourceName, EffectorStatus>,
    /// [`Robot::planning_revision`] at this step.
    pub planning_revision: u64,
}

impl RobotFrame {
    /// Reads every resource of `layout` on `robot`.
    fn of(robot: &dyn Robot, layout: &Layout) -> Self {
        let sensors = layout
            .sensors
            .iter()
            .filter_map(|(name, ty, maps)| {
                let sensed = robot.sense(name)?;
                Some((
                    name.clone(),
                    SensorReading {
                        ty: ty.clone(),
                        maps: maps.clone(),
                        sensed,
                    },
                ))
            })
            .collect();
        let effectors = layout
            .effectors
            .iter()
            .filter_map(|name| Some((name.clone(), robot.effector(name)?)))
            .collect();
        Self {
            time: robot.time(),
            sensors,
            effectors,
            planning_revision: robot.planning_revision(),
        }
    }

    /// Reads every resource of `layout` on `robot` into this frame (one read before, or an
    /// empty one): in place when it holds every resource of the layout and the robot still
    /// has them all, so a robot that keeps its readings allocates nothing; afresh otherwise.
    pub(super) fn read_again(&mut self, robot: &dyn Robot, layout: &Layout) {
        // The layout is in the maps' order (by name), so the two go side by side.
        let in_place = self.sensors.len() == layout.sensors.len()
            && self.effectors.len() == layout.effectors.len()
            && self
                .sensors
                .iter_mut()
                .zip(&layout.sensors)
                .all(|((name, r), (slot, _, _))| {
                    name == slot && robot.sense_into(name, &mut r.sensed)
                })
            && self
                .effectors
                .iter_mut()
                .zip(&layout.effectors)
                .all(|((name, e), slot)| name == slot && robot.effector_into(name, e));
        if in_place {
            self.time = robot.time();
            self.planning_revision = robot.planning_revision();
        } else {
            *self = Self::of(robot, layout);
        }
    }
}

impl Message for RobotFrame {
    type Wire = FrameState;
    type Packing = crate::packing::FramePacking;

    fn to_wire(&self) -> FrameState {
        FrameState {
            time: self.time,
            sensors: self
                .sensors
                .iter()
                .map(|(name, r)| {
                    let maps: Vec<String> = r.maps.iter().map(ToString::to_string).collect();
                    let state = sensor_state(&r.ty, Some(r.sensed.clone()), &maps, self.time);
                    (name.to_string(), state)
                })
                .collect(),
            effectors: self
                .effectors
                .iter()
                .map(|(name, e)| (name.to_string(), e.clone()))
                .collect(),
            planning_revision: self.planning_revision,
        }
    }

    fn from_wire(wire: FrameState) -> Result<Self, Refused> {
        let name = |s: &str| ResourceName::new(s).map_err(Refused::new);
        let mut sensors = BTreeMap::new();
        for (sensor, state) in wire.sensors {
            let value = match state.value {
                Some(v) => Some(
                    Signal::new(state.ty.clone(), v)
                        .map_err(|e| Refused::new(format!("`{sensor}`: {e}")))?,
                ),
                None => None,
            };
            let jacobians = state
                .jacobians
                .iter()
                .map(|b| {
                    let j = b
                        .jacobian
                        .to_dmatrix()
                        .map_err(|e| Refused::new(format!("`{sensor}`: {e}")))?;
                    Ok((name(&b.effector)?, j))
                })
                .collect::<Result<Vec<_>, Refused>>()?;
            let maps = state
                .maps
                .iter()
                .map(|m| name(m))
                .collect::<Result<_, _>>()?;
            sensors.insert(
                name(&sensor)?,
                SensorReading {
                    ty: state.ty,
                    maps,
                    sensed: Sensed { value, jacobians },
                },
            );
        }
        let effectors = wire
            .effectors
            .into_iter()
            .map(|(e, status)| Ok((name(&e)?, status)))
            .collect::<Result<_, Refused>>()?;
        Ok(Self {
            time: wire.time,
            sensors,
            effectors,
            planning_revision: wire.planning_revision,
        })
    }
}

impl Message for Command {
    type Wire = Command;
    type Packing = Unpacked;
    fn to_wire(&self) -> Command {
        self.clone()
    }
    fn from_wire(wire: Command) -> Result<Self, Refused> {
        Ok(wire)
    }
}

/// What a frame holds, fixed for the robot's life: sensors and references with their types and
/// Jacobian mappings, then effectors, each by name (a frame's maps' order).
#[derive(Debug)]
pub(super) struct Layout {
    sensors: Vec<(ResourceName, SignalType, Vec<ResourceName>)>,
    effectors: Vec<ResourceName>,
}

impl Layout {
    pub(super) fn of(resources: &ResourceSet) -> Self {
        let mut effectors: Vec<ResourceName> = resources
            .resources()
            .iter()
            .filter(|r| r.role == Role::Effector)
            .map(|r| r.name.clone())
            .collect();
        let mut sensors = resources
            .resources()
            .iter()
            .filter(|r| r.role != Role::Effector)
            .map(|r| {
                let maps = effectors
                    .iter()
                    .filter(|e| resources.maps(&r.name, e))
                    .cloned()
                    .collect();
                (r.name.clone(), r.ty.clone(), maps)
            })
            .collect::<Vec<_>>();
        sensors.sort_by(|a, b| a.0.cmp(&b.0));
        effectors.sort();
        Self { sensors, effectors }
    }
}

/// Frames a feed keeps after publishing them, to read the next ones into once nothing else
/// holds them (a subscriber in the node may hold the latest one or two while it works).
const SPARE_FRAMES: usize = 3;

/// Publishes a robot's frames: call [`publish`](Self::publish) after every control step.
pub struct FrameFeed {
    /// Reads the robot into a frame (see [`RobotFrame::read_again`]).
    read: Box<dyn Fn(&mut RobotFrame) + Send + Sync>,
    publisher: FramePublisher<RobotFrame>,
    /// Frames published before, oldest first.
    spares: Mutex<std::collections::VecDeque<Arc<RobotFrame>>>,
}

impl std::fmt::Debug for FrameFeed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameFeed")
            .field("uri", self.publisher.uri())
            .finish()
    }
}

impl FrameFeed {
    /// A feed that reads frames with `read` and publishes them on `publisher`.
    pub(super) fn new(
        read: Box<dyn Fn(&mut RobotFrame) + Send + Sync>,
        publisher: FramePublisher<RobotFrame>,
    ) -> Self {
        Self {
            read,
            publisher,
            spares: Mutex::default(),
        }
    }

    /// Reads the robot and publishes its frame; returns the frame's sequence number. The frame
    /// is read into one published before that nothing holds any more, if there is one.
    pub fn publish(&self) -> u64 {
        let mut frame = {
            let mut spares = lock(&self.spares);
            let free = spares.iter_mut().position(|f| Arc::get_mut(f).is_some());
            free.and_then(|i| spares.remove(i)).unwrap_or_default()
        };
        (self.read)(Arc::get_mut(&mut frame).expect("nothing else holds it"));
        let seq = self.publisher.publish(Arc::clone(&frame));
        let mut spares = lock(&self.spares);
        spares.push_back(frame);
        if spares.len() > SPARE_FRAMES {
            spares.pop_front();
        }
        seq
    }

    /// Frames published so far.
    pub fn published(&self) -> u64 {
        self.publisher.published()
    }

    /// The robot service's URI (`cb/<node>/robot/<robot>`).
    pub fn uri(&self) -> &Uri {
        self.publisher.uri()
    }
}
