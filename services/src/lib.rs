//! The control basis: typed resources, kinematics, potentials, controllers, prioritized
//! composition and predicates — the mathematics of the Control Basis API (Hart, Sen, Ou, Grupen),
//! as a pure, synchronous library. No I/O beyond reading a URDF file on request, no async, no
//! middleware: the actor layer (`cb-actors`) runs these pieces live.
//!
//! # Layout
//! - [`signal`]: signal spaces ([`SignalType`]) and checked values ([`Signal`]).
//! - [`resource`]: named, typed resources, the type check of `c(phi, sigma, tau)` and the
//!   enumeration of every legal controller ([`ResourceSet`]).
//! - [`kinematics`]: serial chains from URDF, forward kinematics, geometric Jacobians and their
//!   derivatives ([`RobotModel`], [`Chain`]).
//! - [`potential`]: Hooke's law, manipulability, joint-range centring and the harmonic potential
//!   of a planned field, each with its gradient.
//! - [`control`]: the damped least-squares controller, n-fold subject-to composition, control laws
//!   bound to resources and stepped against a [`Plant`] ([`ControlLaw`], [`BoundLaw`]).
//! - [`predicate`]: `phidot` estimation and the predicates `X - 0 1` that form the discrete state.
//! - [`plant`]: [`ChainPlant`], one chain in pure kinematic simulation (tests, benchmarks, examples).
//! - [`learn`]: tabular Q-learning and SARSA(lambda) over predicate states, seeded, with
//!   termination kept apart from truncation ([`learn::Learner`]).
//! - [`stereo`]: triangulation of a point from two camera headings.
//! - [`harmonic`]: harmonic-function path planning on 2D and 3D grids ([`harmonic::solve`]), and
//!   the solved potential placed in the world ([`harmonic::HarmonicField`]).
//! - [`world`]: the parry3d collision world of obstacles and coloured objects ([`world::World`])
//!   and the occupancy of planning grids it gives ([`world::Occupancy`]).
//! - [`math`]: the nalgebra aliases used throughout.
//!
//! # Entry points
//! Build a [`ResourceSet`] for a robot, write a [`ControlLaw`] (or pick from
//! [`ResourceSet::legal_controllers`]), bind it with [`BoundLaw::bind`], then call
//! [`BoundLaw::step`] once per cycle with the robot's current state as a [`Plant`].
//!
//! ```
//! use cb_services::{BoundLaw, ChainPlant, ControlLaw, ControllerSpec, PotentialKind, ResourceName, RobotModel, Signal};
//! use cb_services::math::Vector3;
//!
//! let model = RobotModel::from_urdf_str(include_str!("../../models/panda.urdf"))?;
//! let mut arm = ChainPlant::new(model.chain("panda_hand")?, "arm", &[0.0, -0.5, 0.0, -2.0, 0.0, 1.6, 0.7])?;
//! arm.set_reference("goal", Signal::position(&Vector3::new(0.5, 0.2, 0.4))?)?;
//! let name = |s: &str| ResourceName::new(s);
//! // c(hooke, arm/position - goal, arm), then joint centring subject-to it.
//! let law = ControlLaw::prioritized([
//!     ControllerSpec { potential: PotentialKind::Hooke, feedback: name("arm/position")?, reference: Some(name("goal")?), effector: name("arm")? },
//!     ControllerSpec { potential: PotentialKind::JointCentring, feedback: name("arm/joints")?, reference: None, effector: name("arm")? },
//! ]);
//! let mut bound = BoundLaw::bind(law, &arm.resources())?;
//! for _ in 0..400 {
//!     let step = bound.step(&arm, 0.01)?;
//!     arm.apply(&step)?;
//! }
//! assert!((arm.kinematics().position() - Vector3::new(0.5, 0.2, 0.4)).norm() < 1e-3);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod control;
pub mod harmonic;
pub mod kinematics;
pub mod learn;
pub mod math;
pub mod plant;
pub mod potential;
pub mod predicate;
pub mod resource;
pub mod signal;
pub mod stereo;
pub mod world;

pub use control::{BoundLaw, ControlLaw, Damping, Plant, Projection, Step, StepSettings};
pub use kinematics::{Chain, Kinematics, RobotModel};
pub use plant::ChainPlant;
pub use potential::PotentialKind;
pub use predicate::{Predicate, State, StatePattern};
pub use resource::{ControllerSpec, Resource, ResourceName, ResourceSet, Role};
pub use signal::{Signal, SignalType};

/// Property tests run from a fixed seed, so a run is reproducible and a failure can be replayed.
#[cfg(test)]
pub(crate) fn test_config(cases: u32) -> proptest::test_runner::Config {
    proptest::test_runner::Config {
        cases,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0xCB),
        ..Default::default()
    }
}
