//! Schemas run on a simulated robot: the developmental assembler's [`Environment`] for any
//! [`Schema`], and the two programs of the paper's section V, SEARCHTRACK and REACHGRAB.
//!
//! [`SchemaEnv`] binds a schema — its state, its actions (control laws and other schemas) and its
//! own references — to a [`Sim`], and runs episodes on it. Every episode resets the simulation
//! from the episode's seed, with the red ball placed at random by the task's [`Placement`]
//! (often out of view of the head's home pose; for REACHGRAB sometimes out of the arm's reach).
//!
//! **State.** Each [`Element`] of the schema's state gives one predicate:
//! - a controller: `-` while its stimulus (feedback or reference) is absent; otherwise `X` until
//!   it has run in the episode, then the predicate it ended its latest run with;
//! - a schema: `X` until it has run; then the convergence of its value in its own state now
//!   (`cb_services::learn::convergence`): `1` at its goals and the other maxima of its value
//!   (no action likely to climb), `0` where an action is likely to climb, `-` in a state it never
//!   saw.
//!
//! **Actions.** A law runs until no controller in it is active (each is quiescent or without a
//! stimulus), until a state element it does not run changes (a fingertip comes into range, the
//! ball comes into view), or for [`ACTION_LIMIT`] simulated seconds (or the action's own
//! `limit`, at most 60: a drive across a room takes longer than a reach). A schema runs its greedy
//! policy until its goal or its own action limit: a temporally extended action. A [`Search`]
//! reference is drawn anew whenever a law that uses it starts, and a schema that reaches its goal
//! remembers where (SEARCH's saccades to where the cue was seen before).
//!
//! **Two paths.** [`SchemaEnv::with_actors`] runs episodes as actor trees on a node: the
//! simulated robot is served (lockstep), the schema's references are reference services, and
//! each episode is one supervisor tree ([`episode`]): the episode's supervisor starts a [`Law`]
//! supervisor for each law action (it binds the law by URI, reads the robot's frames, owns its
//! controllers' actors and steps once per frame), stops it when the action ends (its
//! controllers torn down, its effectors holding), and tears down what is left at the episode's
//! end. [`SchemaEnv::new`] steps the same laws directly on the simulation (no services in
//! between): the oracle, and the fast path, where an episode takes milliseconds. Both give the
//! same episodes, bit for bit, for a seed (a test checks it, and the `episodes` bench on every
//! run).

use std::cell::{Ref, RefCell};
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use cb_actors::assembler::{self, Environment, Task};
use cb_actors::contract::{self, Address, AddressError, QualifyError, ServiceKind};
use cb_actors::law::SetLawError;
use cb_actors::law::Snapshot;
use cb_actors::memory::MemoryError;
use cb_actors::memory::{Action, Element, Provenance, Reference, SCHEMA_VERSION, Schema, Search};
use cb_actors::{CommandError, Law, LawConfig, ReferenceService};
use cb_actors::{Robot, syntax};
use cb_runtime::node::{Node, NodeConfig, NodeError, ServiceHandle};
use cb_runtime::wire::Operation;
use cb_services::control::StepError;
use cb_services::learn::{LearnConfig, Table};
use cb_services::math::Isometry3;
use cb_services::resource::TypeError;
use cb_services::signal::HeadingFrame;
use cb_services::signal::SignalError;
use cb_services::{
    BoundLaw, ControlLaw, ControllerSpec, Plant, PotentialKind, Predicate, Resource, ResourceName,
    ResourceSet, Role, Signal, SignalType, State, StatePattern,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::host::{HostError, Pace, SimHost};
pub use crate::model::Placement;
use crate::model::{Model, SensorSpec};
use crate::sim::{Sim, SimConfig, SimError};

/// Simulated seconds a law may run as one action.
pub const ACTION_LIMIT: f64 = 4.0;
/// Simulation steps per control cycle (10 ms).
const STEPS_PER_CYCLE: u64 = 2;
/// Actions a schema used inside another may take before it gives up.
const SUB_ACTIONS: usize = 8;

impl Placement {
    /// Where an episode drawn from `seed` puts the red ball.
    pub fn ball(&self, seed: u64) -> [f64; 3] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EA4C4);
        let (x, y) = (
            rng.gen_range(self.x.0..self.x.1),
            rng.gen_range(self.y.0..self.y.1),
        );
        [x, y, self.z]
    }

    /// `model`'s world with the red ball where an episode drawn from `seed` puts it.
    pub fn world(&self, model: &Model, seed: u64) -> Result<cb_services::world::World, SimError> {
        let mut world = model.default_world();
        let [x, y, z] = self.ball(seed);
        world
            .set_pose("red_ball", Isometry3::translation(x, y, z))
            .map_err(|e| SimError::Config(e.to_string()))?;
        Ok(world)
    }

    /// Where `schema`'s episodes put the ball on `model`: where its spec said (the schema's
    /// `placement`), else within (and beyond) the arm's span when the schema controls a link's
    /// position, anywhere the robot can look otherwise.
    pub fn for_schema(model: &Model, schema: &Schema) -> Result<Self, BindError> {
        if let Some(p) = schema.placement {
            return Ok(Self {
                x: (p.x[0], p.x[1]),
                y: (p.y[0], p.y[1]),
                z: p.z,
            });
        }
        let reaches = schema.bindings().iter().any(|b| {
            let local = b.as_str().split_once('/').map_or(b.as_str(), |(_, l)| l);
            model
                .sensors()
                .iter()
                .any(|s| matches!(s, SensorSpec::Position { name, .. } if name == local))
        });
        model
            .placement(reaches)
            .ok_or_else(|| BindError::NoPlacement(model.name().to_string()))
    }
}

/// Why a schema does not bind to a robot.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BindError {
    #[error("schema `{schema}` names `{name}`, which is not on node `{node}`")]
    Node {
        schema: String,
        name: String,
        node: String,
    },
    #[error("schema `{schema}`: `{name}` is not a resource of {robot}")]
    Missing {
        schema: String,
        name: String,
        robot: String,
    },
    #[error("{robot} has no camera `{camera}` that sees hues; its cameras: {}", cameras.join(", "))]
    Camera {
        camera: String,
        robot: String,
        cameras: Vec<String>,
    },
    #[error("schema `{schema}`: reference `{name}` is also a {robot} resource of another type")]
    Clash {
        schema: String,
        name: String,
        robot: String,
    },
    #[error("schema `{schema}`, action `{action}`: {reason}")]
    Law {
        schema: String,
        action: String,
        reason: String,
    },
    #[error("schema `{schema}` uses `{used}`: {source}")]
    Use {
        schema: String,
        used: String,
        #[source]
        source: Box<MemoryError>,
    },
    #[error("schema `{schema}`, reference `{name}`: {source}")]
    Value {
        schema: String,
        name: String,
        #[source]
        source: SignalError,
    },
    #[error(
        "{0} has no placement in its description: say where episodes put the red ball \
         (`[placement]`)"
    )]
    NoPlacement(String),
    #[error("schema `{0}` uses schemas too deep (a cycle?)")]
    Depth(String),
    #[error("the episodes' node: {0}")]
    Actors(Box<HostError>),
    #[error("the episodes' runtime: {0}")]
    Runtime(#[source] std::io::Error),
    #[error(transparent)]
    Qualify(Box<QualifyError>),
    #[error(transparent)]
    Type(Box<TypeError>),
    #[error(transparent)]
    Sim(Box<SimError>),
}

/// `From` for the large errors binds and runs meet, boxed so that a `Result` stays small.
macro_rules! boxed_from {
    ($to:ident :: $variant:ident ( $from:ty )) => {
        impl From<$from> for $to {
            fn from(e: $from) -> Self {
                Self::$variant(Box::new(e.into()))
            }
        }
    };
}
boxed_from!(BindError::Actors(HostError));
boxed_from!(BindError::Actors(NodeError));
boxed_from!(BindError::Qualify(QualifyError));
boxed_from!(BindError::Type(TypeError));
boxed_from!(BindError::Sim(SimError));
boxed_from!(RunError::Step(StepError));
boxed_from!(RunError::Node(NodeError));
boxed_from!(RunError::Sim(SimError));

/// Why an episode could not start or an action could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    #[error("{schema} has no action {action}")]
    NoAction { schema: String, action: usize },
    #[error("{0} has no actions")]
    NoActions(String),
    #[error("no reference {0}")]
    NoReference(ResourceName),
    #[error(transparent)]
    Value(#[from] SignalError),
    #[error(transparent)]
    Step(Box<StepError>),
    #[error(transparent)]
    Command(#[from] CommandError),
    #[error("{0} stopped")]
    Stopped(String),
    #[error("{0} did not answer within {CYCLE_WAIT:?}")]
    Timeout(String),
    #[error("{schema}: {source}")]
    Bind {
        schema: String,
        #[source]
        source: Box<SetLawError>,
    },
    #[error(transparent)]
    Node(Box<NodeError>),
    #[error(transparent)]
    Sim(Box<SimError>),
}

/// The actor-tree path: the robot served on a node in lockstep, the references as services, the
/// supervisor of the episode in progress, and a runtime to drive the supervisors from the
/// environment's synchronous calls.
#[derive(Debug)]
struct Live {
    rt: tokio::runtime::Runtime,
    node: Arc<Node>,
    host: SimHost,
    _references: Vec<ServiceHandle>,
    config: LawConfig,
    /// The supervisor of the episode in progress.
    episode: EpisodeTree,
}

impl Live {
    /// Ends the episode in progress (its tree torn down) and begins the next one.
    fn next_episode(&mut self) {
        let next = EpisodeTree::new(self.episode.number() + 1);
        let done = std::mem::replace(&mut self.episode, next);
        self.rt.block_on(done.end());
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        let done = std::mem::replace(&mut self.episode, EpisodeTree::new(0));
        self.rt.block_on(done.end());
    }
}

/// How long the environment waits for a supervisor's cycle.
const CYCLE_WAIT: Duration = Duration::from_secs(5);

/// The robot, its references and what the searches remember, shared by every schema in a tree.
#[derive(Debug)]
struct Body {
    sim: Arc<Mutex<Sim>>,
    live: Option<Live>,
    model: Model,
    /// The resources the schemas name, under the robot's own (local) names, with their
    /// references.
    resources: ResourceSet,
    values: BTreeMap<ResourceName, Signal>,
    searches: BTreeMap<ResourceName, Search>,
    rng: ChaCha8Rng,
    /// The last cycle's snapshot, which the next is read into (see [`Body::snapshot`]).
    view: RefCell<Snapshot>,
}

impl Body {
    fn sim(&self) -> MutexGuard<'_, Sim> {
        self.sim.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The robot's resources and the references now, read into the last snapshot
    /// ([`Snapshot::read_robot`]: the same snapshot as one read afresh, without allocating).
    /// Panics if the last one is still borrowed.
    fn snapshot(&self) -> Ref<'_, Snapshot> {
        {
            let mut view = self.view.borrow_mut();
            view.read_robot(&*self.sim(), &self.resources);
            for (n, v) in &self.values {
                view.set_signal(n, v);
            }
        }
        self.view.borrow()
    }

    /// The snapshot [`snapshot`](Self::snapshot) read last, not read again: for a caller that
    /// knows nothing has changed since (the robot has not stepped, no reference was set).
    fn last_snapshot(&self) -> Ref<'_, Snapshot> {
        self.view.borrow()
    }

    /// [`snapshot`](Self::snapshot) as a value of its own, for a caller that goes on to
    /// change the body.
    fn fresh_snapshot(&self) -> Snapshot {
        let mut s = Snapshot::of_robot(&*self.sim(), &self.resources);
        for (n, v) in &self.values {
            s.set_signal(n, v);
        }
        s
    }

    fn dt(&self) -> f64 {
        self.sim().config().dt * STEPS_PER_CYCLE as f64
    }

    /// Draws a searched reference's next value.
    fn draw(&mut self, name: &ResourceName) -> Result<(), RunError> {
        let Some(search) = self.searches.get(name) else {
            return Ok(());
        };
        let value: Vec<f64> = if !search.memory.is_empty() && self.rng.gen_bool(search.recall) {
            let i = self.rng.gen_range(0..search.memory.len());
            let spread = search.spread;
            search.memory[i]
                .clone()
                .into_iter()
                .map(|m| m + self.rng.gen_range(-spread..=spread))
                .collect()
        } else {
            search
                .lower
                .clone()
                .into_iter()
                .zip(search.upper.clone())
                .map(|(l, u)| if u > l { self.rng.gen_range(l..u) } else { l })
                .collect()
        };
        let ty = self
            .resources
            .get(name)
            .map(|r| r.ty.clone())
            .ok_or_else(|| RunError::NoReference(name.clone()))?;
        let signal = Signal::new(ty, value)?;
        if let Some(live) = &self.live {
            let uri = Address::new(self.model.name(), name.as_str())
                .map_err(|_| RunError::NoReference(name.clone()))?
                .uri(ServiceKind::Reference);
            let set = Operation::Replace {
                state: serde_json::json!({ "value": signal.values() }),
            };
            live.rt
                .block_on(async {
                    tokio::time::timeout(CYCLE_WAIT, live.node.call(&uri, set)).await
                })
                .map_err(|_| RunError::Timeout(uri.to_string()))??;
        }
        self.values.insert(name.clone(), signal);
        Ok(())
    }
}

/// A schema bound to a simulated robot, as an [`Environment`] (see the module documentation).
#[derive(Debug)]
pub struct SchemaEnv {
    body: Body,
    program: Program,
    placement: Placement,
    /// Simulation steps of the episodes before the current one.
    past_steps: u64,
    /// What the searches remembered when the schemas were bound.
    bound: BTreeMap<ResourceName, Search>,
}

impl SchemaEnv {
    /// Binds `schema` (its resources named `<robot>/<name>`) and, through `lookup`, every schema
    /// it uses, to a simulated `model`.
    pub fn new(
        model: &Model,
        schema: &Schema,
        lookup: &dyn Fn(&str) -> Result<Schema, MemoryError>,
        placement: Placement,
    ) -> Result<Self, BindError> {
        let sim = Sim::new(model, model.default_world(), SimConfig::default())?;
        let all = sim.resources();
        let mut body = Body {
            sim: Arc::new(Mutex::new(sim)),
            live: None,
            model: model.clone(),
            resources: ResourceSet::new(),
            values: BTreeMap::new(),
            searches: BTreeMap::new(),
            rng: ChaCha8Rng::seed_from_u64(0),
            view: RefCell::default(),
        };
        let program = Program::bind(schema, lookup, &mut body, &all, 0)?;
        Ok(Self {
            bound: body.searches.clone(),
            body,
            program,
            placement,
            past_steps: 0,
        })
    }

    /// Simulation steps over every episode so far.
    pub fn total_steps(&self) -> u64 {
        self.past_steps + self.body.sim().steps()
    }

    /// The same episodes as actor trees on a node named after the robot, listening on `link`
    /// (see the module documentation): slower by the services in between, and bit for bit the
    /// episodes of [`new`](Self::new) (each supervisor cycles once on each frame the episode's
    /// lockstep publishes).
    pub fn with_actors(
        model: &Model,
        schema: &Schema,
        lookup: &dyn Fn(&str) -> Result<Schema, MemoryError>,
        placement: Placement,
        link: &str,
    ) -> Result<Self, BindError> {
        let mut env = Self::new(model, schema, lookup, placement)?;
        let node = Arc::new(Node::start(&NodeConfig::new(model.name(), &[link], &[]))?);
        let host = SimHost::share(&node, Arc::clone(&env.body.sim), Pace::Lockstep)?;
        let robot = env.body.sim().resources();
        let mut references = Vec::new();
        for r in env.body.resources.resources() {
            if r.role != Role::Reference || robot.get(&r.name).is_some() {
                continue;
            }
            let value = env.body.values.get(&r.name).cloned();
            let service = ReferenceService::new(r.ty.clone(), value);
            references.push(node.serve_as_actor(
                ServiceKind::Reference.as_str(),
                r.name.as_str(),
                service,
            )?);
        }
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(BindError::Runtime)?;
        env.body.live = Some(Live {
            rt,
            node,
            host,
            _references: references,
            // Lockstep: the robot's frames come when the episode steps it, never late.
            config: LawConfig {
                period: Duration::from_millis(1),
                stale_after: None,
                ..LawConfig::default()
            },
            episode: EpisodeTree::new(0),
        });
        Ok(env)
    }

    /// What the schema's own searches remember now, by reference (local names).
    pub fn memory(&self) -> BTreeMap<String, Vec<Vec<f64>>> {
        self.program
            .searches
            .iter()
            .filter_map(|n| {
                self.body
                    .searches
                    .get(n)
                    .map(|s| (n.to_string(), s.memory.clone()))
            })
            .collect()
    }

    /// Forgets what the searches have remembered since the schemas were bound: the next episode
    /// starts from the schemas as stored.
    pub fn restore_memory(&mut self) {
        self.body.searches.clone_from(&self.bound);
    }

    /// `schema` with its searches' memory replaced by what this environment has learned.
    pub fn with_memory(&self, schema: &Schema) -> Schema {
        let memory = self.memory();
        let mut out = schema.clone();
        for r in &mut out.references {
            let Ok(local) = contract::localize(&r.resource.name, self.body.model.name()) else {
                continue;
            };
            if let (Some(s), Some(m)) = (&mut r.search, memory.get(local.as_str())) {
                s.memory = m.clone();
            }
        }
        out
    }
}

impl Environment for SchemaEnv {
    type Error = RunError;

    fn actions(&self) -> usize {
        self.program.actions.len()
    }

    fn reset(&mut self, seed: u64) -> Result<State, RunError> {
        // The last episode's tree is torn down before the robot starts the next.
        if let Some(live) = &mut self.body.live {
            live.next_episode();
        }
        let model = self.body.model.clone();
        let config = SimConfig {
            seed,
            ..SimConfig::default()
        };
        let world = self.placement.world(&model, seed)?;
        self.past_steps += self.body.sim().steps();
        // In place: on the actor-tree path the robot's services serve whatever it holds.
        *self.body.sim() = Sim::new(&model, world, config)?;
        if let Some(live) = &self.body.live {
            live.host.services().feed().publish();
        }
        self.body.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5ACCAD);
        self.program.reset();
        Ok(self.program.observe(&self.body.snapshot()))
    }

    fn act(&mut self, action: usize) -> Result<State, RunError> {
        let s = self.program.act(action, &mut self.body)?;
        if self.program.goals.is_goal(&s) {
            let snapshot = self.body.fresh_snapshot();
            self.program.remember(&mut self.body, &snapshot);
        }
        Ok(s)
    }
}

pub mod drive;
mod episode;
mod paper;
mod program;
mod reachable;
#[cfg(test)]
mod tests;

use episode::EpisodeTree;
pub use paper::{
    reachgrab_schema, reachgrab_task, searchtrack_optimal, searchtrack_schema, searchtrack_task,
};
use program::Program;
pub use reachable::{REACH_TOLERANCE, reachable};
