//! Learning tasks on simulated Dexter, as [`Environment`]s for the developmental assembler.
//!
//! **SEARCHTRACK** (the paper's V.A). The state is the predicate of
//! `track = hooke(left_camera.red, centre, head)` (or the right camera's, for a transferred
//! schema): `-` the red ball is not in view, `0` it is in
//! view and not centred, `1` centred. The actions:
//! - `search`: a saccade — Hooke's law on the head's joints to a pose drawn from where the red cue
//!   was centred in earlier episodes (uniformly over the table's span while there are none);
//! - `track`: the `track` law itself.
//!
//! An action runs until the state changes, its law quiesces, or 3 s of simulated time pass. Each
//! episode places the ball at random on the table (usually out of view of the head's home pose)
//! from the episode's seed. Laws are stepped directly on the simulation (no services in between:
//! the deterministic fast path), so an episode takes a few milliseconds.

use cb_actors::assembler::{Environment, Task};
use cb_actors::contract::LawPhase;
use cb_actors::law::{Snapshot, phase_of};
use cb_actors::{Robot, syntax};
use cb_services::learn::Table;
use cb_services::math::Isometry3;
use cb_services::signal::HeadingFrame;
use cb_services::{BoundLaw, Resource, ResourceName, ResourceSet, Role, Signal, SignalType, State};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::model::RobotKind;
use crate::sim::{Sim, SimConfig, SimError};

/// The actions of SEARCHTRACK, in order.
pub const SEARCHTRACK_ACTIONS: [&str; 2] = ["search", "track"];
const SACCADE: &str = "hooke(head.joints, glance, head)";
/// Simulated seconds an action may run.
const ACTION_LIMIT: f64 = 3.0;
/// Simulation steps per control cycle (10 ms).
const STEPS_PER_CYCLE: u64 = 2;

/// The SEARCHTRACK task: reach `1`, a little cost per action.
pub fn searchtrack_task() -> Task {
    Task {
        goals: vec!["1".into()],
        goal_reward: 1.0,
        step_reward: -0.1,
        max_actions: 8,
    }
}

/// Whether a table's greedy policy is SEARCHTRACK's optimal one: search when the ball is not in
/// view, track when it is.
pub fn searchtrack_optimal(table: &Table) -> bool {
    let s = |x: &str| State::try_from(x.to_string()).expect("valid states");
    table.greedy(&s("-"), &[0, 1]) == Some(0) && table.greedy(&s("0"), &[0, 1]) == Some(1)
}

fn name(s: &str) -> ResourceName {
    ResourceName::new(s).expect("valid resource names")
}

/// SEARCHTRACK on Dexter (see the module documentation).
#[derive(Debug)]
pub struct SearchTrack {
    sim: Sim,
    resources: ResourceSet,
    monitor: BoundLaw,
    track: BoundLaw,
    saccade: BoundLaw,
    centre: Signal,
    glance: Signal,
    /// Head poses at which the red cue was centred, in earlier episodes.
    sightings: Vec<[f64; 2]>,
    rng: ChaCha8Rng,
    state: State,
    track_text: String,
    /// Simulation steps of the episodes before the current one.
    past_steps: u64,
}

impl SearchTrack {
    /// SEARCHTRACK with the left camera.
    pub fn new() -> Result<Self, SimError> {
        Self::with_camera("left_camera")
    }

    /// SEARCHTRACK tracking with `camera` (`left_camera` or `right_camera`).
    pub fn with_camera(camera: &str) -> Result<Self, SimError> {
        let sensor = format!("{camera}.red");
        let track_text = format!("hooke({sensor}, centre, head)");
        let sim = Sim::new(
            RobotKind::Dexter,
            RobotKind::Dexter.default_world(),
            SimConfig::default(),
        )?;
        // Only what the laws use: the snapshot reads each of these every cycle.
        let all = sim.resources();
        let mut resources = ResourceSet::new();
        for n in ["head", "head.joints", sensor.as_str()] {
            let r = all
                .get(&ResourceName::new(n).map_err(|_| SimError::NoEffector(n.to_string()))?)
                .ok_or_else(|| SimError::NoEffector(n.to_string()))?
                .clone();
            resources.add(r).expect("distinct names");
        }
        resources
            .declare_jacobian(&name(&sensor), &name("head"))
            .expect("both are in the set");
        let image = SignalType::Heading {
            frame: HeadingFrame::ImagePlane,
        };
        let head = SignalType::configuration("dexter.head", 2);
        resources
            .add(Resource::new(
                name("centre"),
                Role::Reference,
                image.clone(),
            ))
            .expect("a new name");
        resources
            .add(Resource::new(name("glance"), Role::Reference, head.clone()))
            .expect("a new name");
        let bind = |text: &str| {
            BoundLaw::bind(syntax::parse(text).expect("a valid law"), &resources)
                .expect("the law fits Dexter")
        };
        Ok(Self {
            past_steps: 0,
            monitor: bind(&track_text),
            track: bind(&track_text),
            track_text,
            saccade: bind(SACCADE),
            resources,
            sim,
            centre: Signal::new(image, [0.0, 0.0]).expect("two values"),
            glance: Signal::new(head, [0.0, 0.0]).expect("two values"),
            sightings: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(0),
            state: State(vec![]),
        })
    }

    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// Simulation steps over every episode so far.
    pub fn total_steps(&self) -> u64 {
        self.past_steps + self.sim.steps()
    }

    fn snapshot(&self) -> Snapshot {
        let mut s = Snapshot::of_robot(&self.sim, &self.resources);
        s.insert_signal(name("centre"), self.centre.clone());
        s.insert_signal(name("glance"), self.glance.clone());
        s
    }

    /// Steps the monitor on the current snapshot: the task's state.
    fn observe(&mut self, snapshot: &Snapshot) -> Result<State, String> {
        let dt = self.sim.config().dt * STEPS_PER_CYCLE as f64;
        Ok(self
            .monitor
            .step(snapshot, dt)
            .map_err(|e| e.to_string())?
            .state)
    }

    fn run(&mut self, action: usize) -> Result<State, String> {
        let dt = self.sim.config().dt * STEPS_PER_CYCLE as f64;
        let start = self.state.clone();
        let t0 = self.sim.time();
        let mut law = match action {
            0 => self.saccade.clone(),
            _ => self.track.clone(),
        };
        loop {
            let snapshot = self.snapshot();
            let step = law.step(&snapshot, dt).map_err(|e| e.to_string())?;
            for c in &step.commands {
                self.sim.command(&c.effector, &c.position)?;
            }
            self.sim.step(STEPS_PER_CYCLE);
            let state = self.observe(&self.snapshot())?;
            let quiescent = phase_of(&step.state) == LawPhase::Quiescent;
            if state != start || quiescent || self.sim.time() - t0 > ACTION_LIMIT {
                self.state = state.clone();
                if state.to_string() == "1" {
                    let q = self.sim.joints_of("head").map_err(|e| e.to_string())?;
                    self.sightings.push([q[0], q[1]]);
                }
                return Ok(state);
            }
        }
    }

    /// Draws the next saccade's target.
    fn next_glance(&mut self) -> [f64; 2] {
        if self.sightings.is_empty() {
            [self.rng.gen_range(-0.9..0.9), self.rng.gen_range(0.6..1.3)]
        } else {
            let i = self.rng.gen_range(0..self.sightings.len());
            let [p, t] = self.sightings[i];
            [
                p + self.rng.gen_range(-0.1..0.1),
                t + self.rng.gen_range(-0.1..0.1),
            ]
        }
    }
}

impl Environment for SearchTrack {
    fn actions(&self) -> usize {
        SEARCHTRACK_ACTIONS.len()
    }

    fn reset(&mut self, seed: u64) -> Result<State, String> {
        let config = SimConfig {
            seed,
            ..SimConfig::default()
        };
        let mut world = RobotKind::Dexter.default_world();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EA4C4);
        let (x, y) = (rng.gen_range(0.45..0.9), rng.gen_range(-0.5..0.5));
        world
            .set_pose("red_ball", Isometry3::translation(x, y, 0.74))
            .map_err(|e| e.to_string())?;
        self.past_steps += self.sim.steps();
        self.sim = Sim::new(RobotKind::Dexter, world, config).map_err(|e| e.to_string())?;
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5ACCAD);
        self.monitor = BoundLaw::bind(
            syntax::parse(&self.track_text).expect("valid"),
            &self.resources,
        )
        .map_err(|e| e.to_string())?;
        self.sim
            .place("head", &[0.0, 0.0])
            .map_err(|e| e.to_string())?;
        // Two samples so the monitor's phidot is defined.
        let snapshot = self.snapshot();
        self.observe(&snapshot)?;
        self.sim.step(STEPS_PER_CYCLE);
        let snapshot = self.snapshot();
        self.state = self.observe(&snapshot)?;
        Ok(self.state.clone())
    }

    fn act(&mut self, action: usize) -> Result<State, String> {
        if action >= SEARCHTRACK_ACTIONS.len() {
            return Err(format!("no action {action}"));
        }
        if action == 0 {
            let g = self.next_glance();
            self.glance = Signal::new(self.glance.ty().clone(), g).map_err(|e| e.to_string())?;
        }
        self.run(action)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_actors::assembler::train;
    use cb_services::learn::LearnConfig;

    #[test]
    fn searchtrack_is_learned_on_dexter_and_repeats_for_a_seed() {
        let mut env = SearchTrack::new().unwrap();
        let task = searchtrack_task();
        let run = |env: &mut SearchTrack, episodes| {
            train(
                env,
                LearnConfig::default(),
                &task,
                7,
                episodes,
                &[100],
                &searchtrack_optimal,
                |_, _| {},
            )
            .unwrap()
        };
        let (table, curve) = run(&mut env, 8);
        assert!(searchtrack_optimal(&table), "{table:?}");
        assert!(
            curve.episodes_to_optimal_policy().is_some(),
            "{:?}",
            curve.optimal
        );
        let first = run(&mut SearchTrack::new().unwrap(), 3);
        let second = run(&mut SearchTrack::new().unwrap(), 3);
        assert_eq!(first, second, "bit for bit");
    }
}
