//! Simulated robots for the control basis: Dexter (two 7-DOF arms, three-finger hands, a pan/tilt
//! stereo head), uBot-5 (a planar mobile base, two 4-DOF arms with three-finger hands, a
//! pan/tilt RGB-D camera head), or any URDF with a robot description file, each
//! in a parry3d world of tables, obstacles and coloured objects, served over the runtime as
//! sensor, reference and effector services with the same typed contracts (`cb-actors`).
//!
//! # Layout
//! - [`model`]: the robots, each a URDF and a robot description file (effectors as chains or
//!   hands, sensors, mount, scene, placements): Dexter and uBot-5 built in
//!   (`models/*.robot.toml`), any other read from its files.
//! - [`sim`]: [`Sim`], one robot in its world stepped at a fixed period: servo motors with joint
//!   limits and a command watchdog; encoders, link positions with Jacobians, fingertip contacts,
//!   cameras that see saturated hues (field of view and occlusion by ray casts), stereo
//!   triangulation, depth; seeded noise. Implements [`cb_actors::Robot`].
//! - [`tasks`]: any schema as an environment of the developmental assembler, on the direct path
//!   or as actor trees; SEARCHTRACK and REACHGRAB.
//! - [`learner`]: the learner as a service (`cb/<node>/manager/learning` starts and stops runs
//!   of schema specs, each served as `cb/<node>/learner/<run>` with its progress).
//! - [`learning`]: a spec learned over its seeds, each run judged against a known optimal
//!   policy or a long run's model; the episodes-to-optimal summary; a stored schema run.
//! - [`demo`]: the paper's workflow end to end (`cb demo`): learn SEARCHTRACK and REACHGRAB,
//!   store, transfer to the other arm, to uBot-5 and to a robot of a user's own, run, refuse the
//!   ill-typed.
//! - [`specs`]: schema specs (`cb_actors::spec`) bound to the simulated robot they name; the
//!   two shipped in `specs/`.
//! - [`host`]: serving a [`Sim`] on a node, paced in real time, faster than real time, or stepped
//!   by its owner (lockstep).
//!
//! # Invariants
//! The simulator never reads the wall clock: its time is `steps * dt` and only [`Sim::step`]
//! advances it, so a run is deterministic for a seed. Pacing against the wall clock is the
//! host's, outside the simulation.

pub mod demo;
pub mod host;
pub mod learner;
pub mod learning;
pub mod model;
pub mod parallel;
pub mod sim;
pub mod specs;
pub mod tasks;

pub use host::{HostError, Pace, SimHost};
pub use model::{Model, Placement};
pub use sim::{Sim, SimConfig, SimError};
