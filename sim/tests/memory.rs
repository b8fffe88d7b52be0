//! Memory stays flat over a long learning run: every episode rebuilds the simulation, and
//! nothing of a build may outlive it (issue 14's defect: each build leaked its links' names).
//!
//! A test binary of its own, for its counting allocator.

use std::alloc::System;

use cb_actors::assembler::Environment;
use cb_actors::memory::MemoryError;
use cb_sim::Model;
use cb_sim::tasks::{SchemaEnv, searchtrack_schema};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

#[test]
fn episodes_do_not_grow_memory() {
    let schema = searchtrack_schema(&Model::dexter(), "left_camera").unwrap();
    let none = |n: &str| Err(MemoryError::Missing(n.to_string()));
    let mut env = SchemaEnv::new(
        &Model::dexter(),
        &schema,
        &none,
        Model::dexter().placement(false).unwrap(),
    )
    .unwrap();
    for seed in 0..5 {
        env.reset(seed).unwrap();
    }
    let region = Region::new(GLOBAL);
    let episodes = 40;
    for seed in 5..5 + episodes {
        env.reset(seed).unwrap();
    }
    let stats = region.change();
    let grown = stats.bytes_allocated as isize - stats.bytes_deallocated as isize;
    assert!(
        grown <= 0,
        "{episodes} episodes' resets left {grown} bytes allocated ({} per episode)",
        grown / episodes as isize
    );
}
