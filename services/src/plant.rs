//! A kinematic plant: one chain whose joints follow their position references exactly.
//!
//! [`ChainPlant`] is pure kinematic simulation — no dynamics, no time — for the controller
//! property tests, the benchmarks and `examples/reach`. It exposes, for an arm named `arm`:
//!
//! | resource          | role      | type                   |
//! |-------------------|-----------|------------------------|
//! | `arm`             | effector  | configuration(arm, n)  |
//! | `arm/joints`      | feedback  | configuration(arm, n)  |
//! | `arm/position`    | feedback  | position (of the tip)  |
//! | `arm/orientation` | feedback  | orientation (of the tip) |
//!
//! with Jacobians declared from `arm` to the tip position (linear rows) and orientation (angular
//! rows), plus any reference signals added with [`ChainPlant::set_reference`]. A harmonic field
//! set with [`ChainPlant::set_field`] is the field of `arm/position`, for
//! `c(harmonic, arm/position, arm)`; an occupancy set with [`ChainPlant::set_occupancy`] is the
//! world `c(harmonic, arm/position, goal, arm)` plans over toward a position reference `goal`.

use std::sync::Arc;

use crate::control::{EffectorState, JacobianView, Plant, Step};
use crate::harmonic::HarmonicField;
use crate::kinematics::{Chain, JointRange, Kinematics, KinematicsError};
use crate::resource::{NameError, Resource, ResourceName, ResourceSet, Role};
use crate::signal::{Signal, SignalType};
use crate::world::Occupancy;

/// Why a plant could not be made or changed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlantError {
    #[error(transparent)]
    Name(#[from] NameError),
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    #[error("`{0}` is one of the chain's own resources and cannot be a reference")]
    Taken(ResourceName),
    #[error("the chain to `{0}` has no moving joint")]
    NoJoints(String),
}

/// One chain in kinematic simulation (see the module documentation).
#[derive(Clone, Debug)]
pub struct ChainPlant {
    chain: Chain,
    effector: ResourceName,
    joints: ResourceName,
    position: ResourceName,
    orientation: ResourceName,
    q: Vec<f64>,
    ranges: Vec<JointRange>,
    kin: Kinematics,
    /// Current values of the chain's own sensors, in the order joints, position, orientation.
    own: [Signal; 3],
    references: Vec<(ResourceName, Signal)>,
    /// The harmonic field over the tip position (shared: plants are cloned freely).
    field: Option<Arc<HarmonicField>>,
    /// The occupancy of the tip position's space, for harmonic controllers with a goal.
    occupancy: Option<Arc<Occupancy>>,
}

impl ChainPlant {
    /// The chain under the name `name`, starting at `q` (clamped to the joint ranges).
    pub fn new(chain: Chain, name: &str, q: &[f64]) -> Result<Self, PlantError> {
        if chain.dof() == 0 {
            return Err(PlantError::NoJoints(chain.tip().to_string()));
        }
        chain.check(q)?;
        let ranges = chain.ranges();
        let q: Vec<f64> = q.iter().zip(&ranges).map(|(v, r)| r.clamp(*v)).collect();
        let effector = ResourceName::new(name)?;
        let sub = |s: &str| ResourceName::new(format!("{name}/{s}"));
        let mut kin = chain.workspace();
        chain.compute(&q, &mut kin)?;
        let own = own_signals(&chain, &q, &kin);
        Ok(Self {
            joints: sub("joints")?,
            position: sub("position")?,
            orientation: sub("orientation")?,
            effector,
            chain,
            q,
            ranges,
            kin,
            own,
            references: Vec::new(),
            field: None,
            occupancy: None,
        })
    }

    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    pub fn q(&self) -> &[f64] {
        &self.q
    }

    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }

    /// The names of the effector and of the joint, position and orientation sensors.
    pub fn names(&self) -> [&ResourceName; 4] {
        [
            &self.effector,
            &self.joints,
            &self.position,
            &self.orientation,
        ]
    }

    /// Sets (or adds) a reference signal.
    pub fn set_reference(&mut self, name: &str, signal: Signal) -> Result<(), PlantError> {
        let name = ResourceName::new(name)?;
        if self.names().contains(&&name) {
            return Err(PlantError::Taken(name));
        }
        match self.references.iter_mut().find(|(n, _)| n == &name) {
            Some((_, s)) => *s = signal,
            None => self.references.push((name, signal)),
        }
        Ok(())
    }

    /// Sets the harmonic field of the tip position sensor (replacing any earlier one).
    pub fn set_field(&mut self, field: impl Into<Arc<HarmonicField>>) {
        self.field = Some(field.into());
    }

    /// Removes the harmonic field: harmonic controllers read absent.
    pub fn clear_field(&mut self) {
        self.field = None;
    }

    /// Sets the occupancy of the tip position's space (replacing any earlier one): harmonic
    /// controllers with a goal reference plan their fields over it.
    pub fn set_occupancy(&mut self, occupancy: impl Into<Arc<Occupancy>>) {
        self.occupancy = Some(occupancy.into());
    }

    /// The typed resources, with the Jacobian mappings declared.
    pub fn resources(&self) -> ResourceSet {
        let mut set = ResourceSet::new();
        let config = self.own[0].ty().clone();
        let mut add = |name: &ResourceName, role, ty| {
            set.add(Resource::new(name.clone(), role, ty))
                .expect("the plant's names are distinct (checked by set_reference)");
        };
        add(&self.effector, Role::Effector, config.clone());
        add(&self.joints, Role::Feedback, config);
        add(&self.position, Role::Feedback, SignalType::Position);
        add(&self.orientation, Role::Feedback, SignalType::Orientation);
        for (name, signal) in &self.references {
            add(name, Role::Reference, signal.ty().clone());
        }
        for sensor in [&self.position, &self.orientation] {
            set.declare_jacobian(sensor, &self.effector)
                .expect("both resources were just added");
        }
        set
    }

    /// Moves the joints to `q` (clamped to the ranges). Allocates nothing: the kinematics and
    /// the chain's own signals are updated in place.
    pub fn set_q(&mut self, q: &[f64]) -> Result<(), PlantError> {
        self.chain.check(q)?;
        for ((mine, v), r) in self.q.iter_mut().zip(q).zip(&self.ranges) {
            *mine = r.clamp(*v);
        }
        self.chain.compute(&self.q, &mut self.kin)?;
        let rot = self.kin.orientation();
        let [joints, position, orientation] = &mut self.own;
        joints
            .set(&self.q)
            .expect("q was checked finite and of the chain's dof");
        position
            .set(self.kin.position().as_slice())
            .expect("finite joint values give a finite tip position");
        orientation
            .set(&[rot.w, rot.i, rot.j, rot.k])
            .expect("finite joint values give a finite orientation");
        Ok(())
    }

    /// Applies a step's command for this chain's effector: the ideal position servo.
    pub fn apply(&mut self, step: &Step) -> Result<(), PlantError> {
        match step.commands.iter().find(|c| c.effector == self.effector) {
            Some(cmd) => self.set_q(&cmd.position),
            None => Ok(()),
        }
    }
}

fn own_signals(chain: &Chain, q: &[f64], kin: &Kinematics) -> [Signal; 3] {
    let name = chain_name(chain);
    let config = SignalType::configuration(name, chain.dof());
    let rot = kin.orientation();
    [
        Signal::new(config, q).expect("q was checked finite and of the chain's dof"),
        Signal::position(kin.position()).expect("finite joint values give a finite tip position"),
        Signal::orientation(&rot).expect("finite joint values give a finite orientation"),
    ]
}

fn chain_name(chain: &Chain) -> String {
    format!("{}-{}", chain.base(), chain.tip())
}

impl Plant for ChainPlant {
    fn signal(&self, name: &ResourceName) -> Option<&Signal> {
        if name == &self.joints {
            Some(&self.own[0])
        } else if name == &self.position {
            Some(&self.own[1])
        } else if name == &self.orientation {
            Some(&self.own[2])
        } else {
            self.references
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, s)| s)
        }
    }

    fn jacobian(&self, signal: &ResourceName, effector: &ResourceName) -> Option<JacobianView<'_>> {
        if effector != &self.effector {
            return None;
        }
        let row = if signal == &self.position {
            0
        } else if signal == &self.orientation {
            3
        } else {
            return None;
        };
        // Three of the six rows of the column-major geometric Jacobian.
        let j = self.kin.jacobian();
        Some(JacobianView::from_slice_with_strides(
            &j.as_slice()[row..],
            3,
            j.ncols(),
            1,
            6,
        ))
    }

    fn effector(&self, name: &ResourceName) -> Option<EffectorState<'_>> {
        (name == &self.effector).then_some(EffectorState {
            position: &self.q,
            ranges: &self.ranges,
        })
    }

    fn chain(&self, effector: &ResourceName) -> Option<&Chain> {
        (effector == &self.effector).then_some(&self.chain)
    }

    fn field(&self, feedback: &ResourceName) -> Option<&HarmonicField> {
        if feedback == &self.position {
            self.field.as_deref()
        } else {
            None
        }
    }

    fn occupancy(&self, feedback: &ResourceName) -> Option<&Arc<Occupancy>> {
        (feedback == &self.position)
            .then_some(self.occupancy.as_ref())
            .flatten()
    }
}
