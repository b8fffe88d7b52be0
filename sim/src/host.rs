//! Serving a simulation on a node: its resources as services ([`cb_actors::serve_robot`]), its
//! frames published after every step, and a pacer that steps it against the wall clock.
//!
//! The pacer keeps simulated time at `factor` times wall time: every tick (a few milliseconds of
//! wall time) it steps as many fixed steps as are owed, at most a second's worth at once (so a
//! stalled process catches up without a burst that would starve the laws). In
//! [`Pace::Lockstep`] nothing steps the simulation but its owner, through [`SimHost::step`]:
//! the deterministic mode for learning, tests and benchmarks.

use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use cb_actors::{FrameFeed, RobotServices, serve_robot};
use cb_runtime::node::{Node, NodeError};

use crate::sim::Sim;

/// How simulated time relates to wall time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pace {
    /// One simulated second per wall second.
    RealTime,
    /// `factor` simulated seconds per wall second (above 1: faster than real time).
    Fast { factor: f64 },
    /// Stepped only by [`SimHost::step`].
    Lockstep,
}

impl Pace {
    /// The default for `cb sim`: ten times real time.
    pub const FAST: Self = Self::Fast { factor: 10.0 };

    fn factor(self) -> Option<f64> {
        match self {
            Self::RealTime => Some(1.0),
            Self::Fast { factor } => Some(factor),
            Self::Lockstep => None,
        }
    }
}

/// Why a simulation could not be served.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum HostError {
    #[error("the simulation's speed factor must be above zero, got {0}")]
    Pace(f64),
    #[error(transparent)]
    Node(#[from] NodeError),
}

/// A simulation served on a node. Dropping it stops the pacer and withdraws the services.
#[derive(Debug)]
pub struct SimHost {
    sim: Arc<Mutex<Sim>>,
    services: RobotServices,
    pacer: Option<tokio::task::JoinHandle<()>>,
}

impl SimHost {
    /// Serves `sim` on `node` and paces it. A `Fast` factor must be a finite number above zero.
    pub fn start(node: &Node, sim: Sim, pace: Pace) -> Result<Self, HostError> {
        Self::share(node, Arc::new(Mutex::new(sim)), pace)
    }

    /// [`start`](Self::start) with a simulation its owner keeps a handle to (and may replace
    /// in place: the services serve whatever it holds).
    pub fn share(node: &Node, sim: Arc<Mutex<Sim>>, pace: Pace) -> Result<Self, HostError> {
        if let Some(f) = pace.factor()
            && !(f > 0.0 && f.is_finite())
        {
            return Err(HostError::Pace(f));
        }
        let dt = sim
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .config()
            .dt;
        let name = sim
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .model()
            .name()
            .to_string();
        let services = serve_robot(node, &name, &sim)?;
        services.feed().publish();
        let pacer = pace.factor().map(|factor| {
            let (sim, feed) = (Arc::clone(&sim), Arc::clone(services.feed()));
            node.spawn(pace_loop(sim, feed, dt, factor))
        });
        Ok(Self {
            sim,
            services,
            pacer,
        })
    }

    /// The simulation, shared with its services.
    pub fn sim(&self) -> &Arc<Mutex<Sim>> {
        &self.sim
    }

    /// Steps the simulation `n` times (the owner's clock, for [`Pace::Lockstep`]) and publishes
    /// its frame.
    pub fn step(&self, n: u64) {
        self.sim
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .step(n);
        self.services.feed().publish();
    }

    /// The robot's services (its frame feed, the commands its effectors refused).
    pub fn services(&self) -> &RobotServices {
        &self.services
    }

    /// Runs `f` on the simulation.
    pub fn with<T>(&self, f: impl FnOnce(&mut Sim) -> T) -> T {
        f(&mut self.sim.lock().unwrap_or_else(PoisonError::into_inner))
    }
}

impl Drop for SimHost {
    fn drop(&mut self) {
        if let Some(p) = self.pacer.take() {
            p.abort();
        }
    }
}

async fn pace_loop(sim: Arc<Mutex<Sim>>, feed: Arc<FrameFeed>, dt: f64, factor: f64) {
    let tick = Duration::from_secs_f64((dt / factor).clamp(0.001, 0.01));
    let mut ticks = tokio::time::interval(tick);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let start = tokio::time::Instant::now();
    let mut done: u64 = 0;
    let burst = (factor / dt).ceil().max(1.0) as u64;
    loop {
        ticks.tick().await;
        let owed = (start.elapsed().as_secs_f64() * factor / dt) as u64;
        let n = owed.saturating_sub(done).min(burst);
        if n > 0 {
            sim.lock().unwrap_or_else(PoisonError::into_inner).step(n);
            feed.publish();
            done = if owed - done > burst { owed } else { done + n };
        }
    }
}

#[cfg(test)]
mod tests {
    use cb_actors::{Robot, RobotFrame};
    use cb_runtime::node::NodeConfig;
    use cb_services::ResourceName;
    use cb_testkit::block_on;

    use super::*;
    use crate::{Model, SimConfig};

    /// Frames are read into frames published before once nothing holds those: each is what the
    /// robot reads at its step, and a frame a subscriber still holds is never written again.
    #[test]
    fn frames_read_in_place_are_what_the_robot_reads_and_held_ones_stay_as_they_were() {
        let node = Node::start(&NodeConfig::new("host-frames", &[], &[])).unwrap();
        let model = Model::dexter();
        let sim = Sim::new(&model, model.default_world(), SimConfig::default()).unwrap();
        let host = SimHost::start(&node, sim, Pace::Lockstep).unwrap();
        let uri = host.services().feed().uri().clone();
        let mut stream = block_on(node.subscribe_frames::<RobotFrame>(&uri)).unwrap();
        let arm = ResourceName::new("right_arm").unwrap();
        let mut held: Vec<(usize, Arc<RobotFrame>, RobotFrame)> = Vec::new();
        let mut seen = (0, 0);
        for k in 0..60 {
            // The head turns away from the ball and back: readings come and go.
            let head = if k % 7 < 3 { [1.2, 0.0] } else { [-0.35, 0.95] };
            host.with(|s| s.place("head", &head)).unwrap();
            let q = if k % 10 < 5 { [0.4; 7] } else { [-0.3; 7] };
            host.with(|s| s.command(&arm, &q)).unwrap();
            host.step(2);
            let frame = stream.latest().expect("a frame").frame;
            host.with(|sim| {
                assert_eq!(frame.time, sim.time());
                for (name, reading) in &frame.sensors {
                    let now = sim.sense(name).expect("the robot has it");
                    assert_eq!(reading.sensed, now, "`{name}` at k = {k}");
                    if now.value.is_some() {
                        seen.0 += 1;
                    } else {
                        seen.1 += 1;
                    }
                }
                for (name, status) in &frame.effectors {
                    assert_eq!(Some(status), sim.effector(name).as_ref(), "`{name}`");
                }
            });
            // A subscriber holds every third frame for the next four steps.
            if k % 3 == 0 {
                held.push((k, Arc::clone(&frame), (*frame).clone()));
            }
            held.retain(|(at, frame, copy)| {
                assert_eq!(**frame, *copy, "a held frame was written again");
                at + 4 > k
            });
        }
        assert!(seen.0 > 0 && seen.1 > 0, "readings came and went: {seen:?}");
    }
}
