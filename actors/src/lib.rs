//! The control basis live: sensors, references, effectors, potentials, controllers, control laws
//! and sequences as services on the runtime (`cb-runtime`), so a robot in one process is driven
//! by laws composed in another and every piece is discoverable by URI.
//!
//! # Layout
//! - [`contract`]: the control-basis payloads on the wire (sensor, effector, reference,
//!   potential, controller and law states), defined once; resource addresses `<node>/<name>`.
//! - [`robot`]: the [`Robot`] trait a simulated or real robot implements, and
//!   [`serve_robot`], which serves each of its resources as a sensor, reference or effector
//!   service, with the potentials' catalogue; [`ReferenceService`] for references a client sets.
//! - [`packing`]: a robot frame's packed form (its layout once, then only numbers), which laws
//!   in other processes read.
//! - [`law`]: [`LawRunner`] (one law's control cycle over services: gather with join semantics,
//!   step with nullspace composition, command) and [`Law`], its supervisor (status and
//!   controller services, live law changes, one-for-one restarts with a limit, clean stop).
//! - [`manager`]: [`LawManager`], a service through which any client starts and stops laws on
//!   a node (`cb/<node>/manager/laws`).
//! - [`memory`]: long-term memory — [`memory::Schema`] (a learned program: state and action
//!   definitions, values, transition counts, provenance), [`memory::SchemaStore`] (one versioned
//!   JSON file per schema, atomic writes), transfer by type-checked substitution, of a schema and
//!   the schemas it uses; [`memory_service`] serves a store over Zenoh
//!   (`cb/<node>/memory/schemas`).
//! - [`maps`]: the `FROM=TO` resource maps a transfer applies (node renames, then resource
//!   pairs at once).
//! - [`assembler`]: the developmental assembler's loop — the action space assembled from legal
//!   primitives and their subject-to compositions up to a depth, episodes in an
//!   [`assembler::Environment`], rewards on goal states, training with greedy evaluation.
//! - [`spec`]: schema specs — what to learn (state, actions assembled or stated, references,
//!   goals, rewards, learning parameters, judge, placement) as a TOML file or JSON — checked
//!   against a robot's resources and built into a blank schema.
//! - [`graph`]: a schema's greedy policy as a state-transition graph, in DOT and laid out as SVG.
//! - [`sequence`]: laws run one after another, each until it quiesces or loses its stimulus.
//! - [`syntax`]: the textual form of control laws, with the subject-to operator `<|`.
//!
//! # Entry points
//! A robot process calls [`serve_robot`]; a client binds a law with [`Law::start`] (or steps a
//! [`LawRunner`] itself), and reads the [`contract::LawStatus`] it publishes.

pub mod assembler;
pub mod contract;
pub mod graph;
pub mod law;
pub mod manager;
pub mod maps;
pub mod memory;
pub mod memory_service;
pub mod packing;
pub mod robot;
pub mod sequence;
pub mod spec;
pub mod syntax;

pub use law::{BindError, Cycle, Law, LawConfig, LawRunner};
pub use manager::LawManager;
pub use robot::{
    CommandError, FrameFeed, ReferenceService, Robot, RobotFrame, RobotServices, Sensed,
    SensorReading, serve_potentials, serve_reference, serve_robot,
};

/// Property tests run from a fixed seed, so a run is reproducible and a failure can be replayed.
#[cfg(test)]
pub(crate) fn test_config(cases: u32) -> proptest::test_runner::Config {
    proptest::test_runner::Config {
        cases,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0xCB),
        ..Default::default()
    }
}
