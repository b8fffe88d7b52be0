//! Serving a simulation on a node: its resources as services ([`cb_actors::serve_robot`]), its
//! frames published after every step, and a pacer that steps it against the wall clock.
//!
//! The pacer keeps simulated time at `factor` times wall time: every tick (one step's worth of
//! wall time, between 1 and 10 ms) it steps as many fixed steps as are owed, at most a second's
//! worth at once (so a stalled process catches up without a burst that would starve the laws),
//! and publishes one frame. It is a thread of its own that sleeps to each tick's deadline, so
//! its ticks neither drift nor wait for other tasks: a tick of 1 ms is 1,000 frames a second
//! (on the node's runtime, whose timer rounds up to the millisecond, it was about 885). In
//! [`Pace::Lockstep`] nothing steps the simulation but its owner, through [`SimHost::step`]:
//! the deterministic mode for learning, tests and benchmarks.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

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
    #[error("cannot start the pacer's thread: {0}")]
    Pacer(String),
    #[error(transparent)]
    Node(#[from] NodeError),
}

/// A simulation served on a node. Dropping it stops the pacer and withdraws the services.
#[derive(Debug)]
pub struct SimHost {
    sim: Arc<Mutex<Sim>>,
    services: RobotServices,
    pacer: Option<Pacer>,
}

/// The pacer's thread, and the flag that stops it.
#[derive(Debug)]
struct Pacer {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<()>,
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
        let pacer = match pace.factor() {
            Some(factor) => {
                let (sim, feed) = (Arc::clone(&sim), Arc::clone(services.feed()));
                let stop = Arc::new(AtomicBool::new(false));
                let flag = Arc::clone(&stop);
                let thread = std::thread::Builder::new()
                    .name(format!("cb-pacer-{name}"))
                    .spawn(move || pace_loop(&sim, &feed, dt, factor, &flag))
                    .map_err(|e| HostError::Pacer(e.to_string()))?;
                Some(Pacer { stop, thread })
            }
            None => None,
        };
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
        if let Some(pacer) = self.pacer.take() {
            pacer.stop.store(true, Ordering::Relaxed);
            pacer.thread.thread().unpark();
            // It stops within a step: it is asleep, or stepping at most a second's worth.
            let _ = pacer.thread.join();
        }
    }
}

/// The pacer's loop (see the module documentation), until `stop`. Each tick's deadline is the
/// start plus a whole number of ticks, so lateness never adds up; a tick that comes more than
/// a tick late steps what is owed and goes on from the next deadline still ahead.
fn pace_loop(sim: &Mutex<Sim>, feed: &FrameFeed, dt: f64, factor: f64, stop: &AtomicBool) {
    let tick = Duration::from_secs_f64((dt / factor).clamp(0.001, 0.01));
    let start = Instant::now();
    let mut deadline = start;
    let mut done: u64 = 0;
    let burst = (factor / dt).ceil().max(1.0) as u64;
    while !stop.load(Ordering::Relaxed) {
        deadline += tick;
        let now = Instant::now();
        if deadline > now {
            // Woken early (by `drop`, or spuriously): the loop looks at the flag and the time.
            std::thread::park_timeout(deadline - now);
            if Instant::now() < deadline {
                deadline -= tick;
                continue;
            }
        } else if now - deadline > tick {
            deadline = now;
        }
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

    /// A paced host steps on its own thread, never ahead of its factor times wall time, and
    /// nothing steps or publishes once it is dropped.
    #[test]
    fn a_paced_host_steps_on_its_own_and_stops_when_dropped() {
        let node = Node::start(&NodeConfig::new("host-paced", &[], &[])).unwrap();
        let model = Model::dexter();
        let sim = Sim::new(&model, model.default_world(), SimConfig::default()).unwrap();
        let dt = sim.config().dt;
        let started = Instant::now();
        let host = SimHost::start(&node, sim, Pace::Fast { factor: 10.0 }).unwrap();
        let (sim, feed) = (Arc::clone(host.sim()), Arc::clone(host.services().feed()));
        let time = || sim.lock().unwrap().time();
        while time() < 0.2 && started.elapsed() < Duration::from_secs(20) {
            std::thread::sleep(Duration::from_millis(5));
        }
        let wall = started.elapsed().as_secs_f64();
        assert!(time() >= 0.2, "the pacer stepped: {} s", time());
        assert!(
            time() <= 10.0 * wall + dt,
            "{} s simulated in {wall} s",
            time()
        );
        assert!(feed.published() > 1, "frames were published");
        drop(host);
        let (after, frames) = (time(), feed.published());
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!((time(), feed.published()), (after, frames));
    }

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
