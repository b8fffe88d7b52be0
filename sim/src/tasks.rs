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
//! - a schema: `X` until it has run; then, from the convergence of its value, `1` when its own
//!   state is one of its goals, `0` while its greedy value there is positive, `-` when it expects
//!   nothing.
//!
//! **Actions.** A law runs until no controller in it is active (each is quiescent or without a
//! stimulus), until a state element it does not run changes (a fingertip comes into range, the
//! ball comes into view), or for [`ACTION_LIMIT`] simulated seconds. A schema runs its greedy
//! policy until its goal or its own action limit: a temporally extended action. A [`Search`]
//! reference is drawn anew whenever a law that uses it starts, and a schema that reaches its goal
//! remembers where (SEARCH's saccades to where the cue was seen before).
//!
//! **Two paths.** [`SchemaEnv::new`] steps laws directly on the simulation (no services in
//! between: the deterministic fast path), so an episode takes milliseconds and repeats bit for
//! bit for a seed; learning uses it. [`SchemaEnv::with_actors`] runs the same episodes as actor
//! trees on a node: the simulated robot is served (lockstep), the schema's references are
//! reference services, and each law an episode takes is a [`Law`] supervisor that binds it by
//! URI, reads the robot's frames, owns its controllers' services, steps once per frame and is
//! stopped (its controllers torn down, its effectors holding) when the action ends. Both paths
//! give the same episodes, bit for bit, for a seed (a test checks it).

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
use crate::model::RobotKind;
use crate::sim::{Sim, SimConfig, SimError};

/// Simulated seconds a law may run as one action.
pub const ACTION_LIMIT: f64 = 4.0;
/// Simulation steps per control cycle (10 ms).
const STEPS_PER_CYCLE: u64 = 2;
/// Actions a schema used inside another may take before it gives up.
const SUB_ACTIONS: usize = 8;

/// Where an episode puts the red ball.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Uniform ranges of the ball's centre in the world frame.
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub z: f64,
}

impl Placement {
    /// Dexter's table, as SEARCHTRACK uses it: anywhere the head can look.
    pub const DEXTER_TABLE: Self = Self {
        x: (0.45, 0.9),
        y: (-0.5, 0.5),
        z: 0.74,
    };
    /// Dexter's table for REACHGRAB: the far side and the left end are out of the right arm's
    /// reach.
    pub const DEXTER_REACH: Self = Self {
        x: (0.4, 1.0),
        y: (-0.5, 0.55),
        z: 0.74,
    };
    /// uBot-5's low table; its far edge is out of the arm's reach.
    pub const UBOT5_TABLE: Self = Self {
        x: (0.27, 0.62),
        y: (-0.35, 0.3),
        z: 0.335,
    };

    /// The placement a task uses on `kind`.
    pub fn for_task(kind: RobotKind, reach: bool) -> Self {
        match (kind, reach) {
            (RobotKind::Dexter, false) => Self::DEXTER_TABLE,
            (RobotKind::Dexter, true) => Self::DEXTER_REACH,
            (RobotKind::Ubot5, _) => Self::UBOT5_TABLE,
        }
    }

    /// Where `schema`'s episodes put the ball on `kind`: within the arm's span when one of its
    /// resources is an arm.
    pub fn for_schema(kind: RobotKind, schema: &Schema) -> Self {
        let reaches = schema
            .bindings()
            .iter()
            .any(|b| b.as_str().ends_with("_arm"));
        Self::for_task(kind, reaches)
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
        robot: &'static str,
    },
    #[error("{robot} has no camera `{camera}` that sees hues; its cameras: {}", cameras.join(", "))]
    Camera {
        camera: String,
        robot: &'static str,
        cameras: Vec<String>,
    },
    #[error("schema `{schema}`: reference `{name}` is also a {robot} resource of another type")]
    Clash {
        schema: String,
        name: String,
        robot: &'static str,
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

/// The actor-tree path: the robot served on a node in lockstep, the references as services, and
/// a runtime to drive the laws' supervisors from the environment's synchronous calls.
#[derive(Debug)]
struct Live {
    rt: tokio::runtime::Runtime,
    node: Arc<Node>,
    host: SimHost,
    _references: Vec<ServiceHandle>,
    config: LawConfig,
    laws: u64,
}

/// How long the environment waits for a supervisor's cycle.
const CYCLE_WAIT: Duration = Duration::from_secs(5);

/// The robot, its references and what the searches remember, shared by every schema in a tree.
#[derive(Debug)]
struct Body {
    sim: Arc<Mutex<Sim>>,
    live: Option<Live>,
    kind: RobotKind,
    /// The resources the schemas name, under the robot's own (local) names, with their
    /// references.
    resources: ResourceSet,
    values: BTreeMap<ResourceName, Signal>,
    searches: BTreeMap<ResourceName, Search>,
    rng: ChaCha8Rng,
}

impl Body {
    fn sim(&self) -> MutexGuard<'_, Sim> {
        self.sim.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn snapshot(&self) -> Snapshot {
        let mut s = Snapshot::of_robot(&*self.sim(), &self.resources);
        for (n, v) in &self.values {
            s.insert_signal(n.clone(), v.clone());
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
            let uri = Address::new(self.kind.name(), name.as_str())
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

#[derive(Debug)]
enum Slot {
    Controller {
        spec: ControllerSpec,
        ran: Option<Predicate>,
    },
    Schema {
        sub: usize,
        ran: bool,
    },
}

#[derive(Debug)]
enum Act {
    Law {
        law: Box<BoundLaw>,
        /// The law as the schema names it (`<robot>/<name>`), for the actor-tree path.
        spec: ControlLaw,
        /// For each controller of the law, the state slot it is (if any).
        slots: Vec<Option<usize>>,
        /// The searched references its controllers use.
        draws: Vec<ResourceName>,
    },
    Schema {
        sub: usize,
    },
}

/// Where a law action started: the state slots its controllers are, the others, the state and
/// the robot's clock.
struct Start {
    slots: Vec<Option<usize>>,
    others: Vec<usize>,
    state: State,
    t0: f64,
}

/// One schema bound to the body.
#[derive(Debug)]
struct Program {
    name: String,
    goals: Task,
    table: Table,
    state: Vec<Slot>,
    actions: Vec<Act>,
    subs: Vec<Program>,
    /// The searched references this schema defines (remembered at its goals).
    searches: Vec<ResourceName>,
}

fn present(spec: &ControllerSpec, plant: &Snapshot) -> bool {
    plant.signal(&spec.feedback).is_some()
        && spec
            .reference
            .as_ref()
            .is_none_or(|r| plant.signal(r).is_some())
}

impl Program {
    fn bind(
        schema: &Schema,
        lookup: &dyn Fn(&str) -> Result<Schema, MemoryError>,
        body: &mut Body,
        all: &ResourceSet,
        depth: usize,
    ) -> Result<Self, BindError> {
        if depth > cb_actors::memory::MAX_DEPTH {
            return Err(BindError::Depth(schema.name.clone()));
        }
        let node = body.kind.name();
        let local = |n: &ResourceName| -> Result<ResourceName, BindError> {
            contract::localize(n, node).map_err(|_: AddressError| BindError::Node {
                schema: schema.name.clone(),
                name: n.to_string(),
                node: node.to_string(),
            })
        };
        let localize = |c: &ControllerSpec| -> Result<ControllerSpec, BindError> {
            Ok(ControllerSpec {
                potential: c.potential,
                feedback: local(&c.feedback)?,
                reference: c.reference.as_ref().map(&local).transpose()?,
                effector: local(&c.effector)?,
            })
        };
        // The schema's resources: the robot's, then its own references.
        let mut searches = Vec::new();
        for r in &schema.references {
            let name = local(&r.resource.name)?;
            match body.resources.get(&name).or_else(|| all.get(&name)) {
                Some(have) if have.ty != r.resource.ty => {
                    return Err(BindError::Clash {
                        schema: schema.name.clone(),
                        name: name.to_string(),
                        robot: node,
                    });
                }
                Some(_) => {}
                None => body
                    .resources
                    .add(Resource::new(
                        name.clone(),
                        Role::Reference,
                        r.resource.ty.clone(),
                    ))
                    .expect("a new name"),
            }
            if let Some(v) = &r.value {
                let signal = Signal::new(r.resource.ty.clone(), v.clone()).map_err(|source| {
                    BindError::Value {
                        schema: schema.name.clone(),
                        name: name.to_string(),
                        source,
                    }
                })?;
                body.values.insert(name.clone(), signal);
            }
            if let Some(s) = &r.search {
                let remember = local(&s.remember)?;
                body.searches.entry(name.clone()).or_insert_with(|| Search {
                    remember: remember.clone(),
                    ..s.clone()
                });
                searches.push((name, remember));
            }
        }
        let need = |n: &ResourceName, body: &mut Body| -> Result<(), BindError> {
            if body.resources.get(n).is_some() {
                return Ok(());
            }
            let r = all.get(n).ok_or_else(|| BindError::Missing {
                schema: schema.name.clone(),
                name: n.to_string(),
                robot: node,
            })?;
            body.resources.add(r.clone()).expect("a new name");
            let names: Vec<ResourceName> = body
                .resources
                .resources()
                .iter()
                .map(|r| r.name.clone())
                .collect();
            for other in names {
                for (s, e) in [(n, &other), (&other, n)] {
                    if all.maps(s, e) {
                        body.resources
                            .declare_jacobian(s, e)
                            .expect("both are in the set");
                    }
                }
            }
            Ok(())
        };
        // What a search remembers is read at the schema's goals.
        for (_, remember) in &searches {
            need(remember, body)?;
        }
        let searches: Vec<ResourceName> = searches.into_iter().map(|(n, _)| n).collect();
        let mut subs: Vec<Program> = Vec::new();
        let sub_of = |name: &str, body: &mut Body, subs: &mut Vec<Program>| {
            if let Some(i) = subs.iter().position(|p| p.name == name) {
                return Ok(i);
            }
            let used = lookup(name).map_err(|source| BindError::Use {
                schema: schema.name.clone(),
                used: name.to_string(),
                source: Box::new(source),
            })?;
            subs.push(Program::bind(&used, lookup, body, all, depth + 1)?);
            Ok::<usize, BindError>(subs.len() - 1)
        };
        let mut state = Vec::new();
        for e in &schema.state {
            state.push(match e {
                Element::Controller { controller } => {
                    let spec = localize(controller)?;
                    for n in [
                        Some(&spec.feedback),
                        spec.reference.as_ref(),
                        Some(&spec.effector),
                    ]
                    .into_iter()
                    .flatten()
                    {
                        need(n, body)?;
                    }
                    Slot::Controller { spec, ran: None }
                }
                Element::Schema { name } => Slot::Schema {
                    sub: sub_of(name, body, &mut subs)?,
                    ran: false,
                },
            });
        }
        let mut actions = Vec::new();
        for a in &schema.actions {
            actions.push(match a {
                Action::Law { name, law } => {
                    let spec = law.clone();
                    let mut bound = law.clone();
                    for e in &mut bound.controllers {
                        e.controller = localize(&e.controller)?;
                        let c = &e.controller;
                        for n in [Some(&c.feedback), c.reference.as_ref(), Some(&c.effector)]
                            .into_iter()
                            .flatten()
                        {
                            need(n, body)?;
                        }
                    }
                    let slots = bound
                        .controllers
                        .iter()
                        .map(|e| {
                            state.iter().position(|s| {
                                matches!(s, Slot::Controller { spec, .. } if *spec == e.controller)
                            })
                        })
                        .collect();
                    let draws = bound
                        .controllers
                        .iter()
                        .filter_map(|e| e.controller.reference.clone())
                        .filter(|r| body.searches.contains_key(r))
                        .collect();
                    let law =
                        BoundLaw::bind(bound, &body.resources).map_err(|e| BindError::Law {
                            schema: schema.name.clone(),
                            action: name.clone(),
                            reason: e.to_string(),
                        })?;
                    Act::Law {
                        law: Box::new(law),
                        spec,
                        slots,
                        draws,
                    }
                }
                Action::Schema { name } => Act::Schema {
                    sub: sub_of(name, body, &mut subs)?,
                },
            });
        }
        Ok(Self {
            name: schema.name.clone(),
            goals: Task {
                goals: schema.goals.clone(),
                goal_reward: 0.0,
                step_reward: 0.0,
                max_actions: SUB_ACTIONS,
            },
            table: schema.table.clone(),
            state,
            actions,
            subs,
            searches,
        })
    }

    /// Forgets what ran: a new episode.
    fn reset(&mut self) {
        for s in &mut self.state {
            match s {
                Slot::Controller { ran, .. } => *ran = None,
                Slot::Schema { ran, .. } => *ran = false,
            }
        }
        self.subs.iter_mut().for_each(Program::reset);
    }

    fn observe(&self, plant: &Snapshot) -> State {
        State(
            self.state
                .iter()
                .map(|s| match s {
                    Slot::Controller { spec, ran } => {
                        if present(spec, plant) {
                            ran.unwrap_or(Predicate::Unknown)
                        } else {
                            Predicate::Absent
                        }
                    }
                    Slot::Schema { ran: false, .. } => Predicate::Unknown,
                    Slot::Schema { sub, ran: true } => self.subs[*sub].predicate(plant),
                })
                .collect(),
        )
    }

    /// This schema's own predicate, from the convergence of its value (see the module
    /// documentation).
    fn predicate(&self, plant: &Snapshot) -> Predicate {
        let s = self.observe(plant);
        let all: Vec<usize> = (0..self.actions.len()).collect();
        if self.goals.is_goal(&s) {
            Predicate::Converged
        } else if self.table.values.contains_key(&s) && self.table.max(&s, &all) > 0.0 {
            Predicate::Active
        } else {
            Predicate::Absent
        }
    }

    /// Remembers, for each search this schema defines, the value its feedback has now.
    fn remember(&self, body: &mut Body, plant: &Snapshot) {
        for name in &self.searches {
            if let Some(search) = body.searches.get_mut(name)
                && let Some(v) = plant.signal(&search.remember)
            {
                search.remember(v.values().to_vec());
            }
        }
    }

    fn act(&mut self, action: usize, body: &mut Body) -> Result<State, RunError> {
        match self.actions.get(action) {
            None => Err(RunError::NoAction {
                schema: self.name.clone(),
                action,
            }),
            Some(Act::Schema { sub }) => {
                let sub = *sub;
                for s in &mut self.state {
                    if matches!(s, Slot::Schema { sub: k, .. } if *k == sub) {
                        *s = Slot::Schema { sub, ran: true };
                    }
                }
                self.subs[sub].run_greedy(body)?;
                Ok(self.observe(&body.snapshot()))
            }
            Some(Act::Law { .. }) => self.run_law(action, body),
        }
    }

    fn run_law(&mut self, action: usize, body: &mut Body) -> Result<State, RunError> {
        if body.live.is_some() {
            return self.run_law_live(action, body);
        }
        let Act::Law { law, .. } = &self.actions[action] else {
            unreachable!("a law action");
        };
        let mut law = (**law).clone();
        let Start {
            slots,
            others,
            state: start,
            t0,
        } = self.start_law(action, body)?;
        let dt = body.dt();
        loop {
            let snapshot = body.snapshot();
            let step = law.step(&snapshot, dt)?;
            {
                let mut sim = body.sim();
                for c in &step.commands {
                    sim.command(&c.effector, &c.position)?;
                }
                sim.step(STEPS_PER_CYCLE);
            }
            if let Some(now) = self.after_cycle(&step.state, &slots, &others, &start, t0, body) {
                return Ok(now);
            }
        }
    }

    /// Starts a law action: draws its searched references, and notes where it starts from.
    fn start_law(&self, action: usize, body: &mut Body) -> Result<Start, RunError> {
        let Act::Law { slots, draws, .. } = &self.actions[action] else {
            unreachable!("a law action");
        };
        for d in draws {
            body.draw(d)?;
        }
        Ok(Start {
            others: (0..self.state.len())
                .filter(|i| !slots.contains(&Some(*i)))
                .collect(),
            slots: slots.clone(),
            state: self.observe(&body.snapshot()),
            t0: body.sim().time(),
        })
    }

    /// Takes the predicates a law's cycle reported; the state reached when the action ends here
    /// (nothing in the law active, another state element changed, or the time limit).
    fn after_cycle(
        &mut self,
        predicates: &State,
        slots: &[Option<usize>],
        others: &[usize],
        start: &State,
        t0: f64,
        body: &Body,
    ) -> Option<State> {
        for (p, slot) in predicates.0.iter().zip(slots) {
            if let (Some(i), false) = (slot, *p == Predicate::Absent)
                && let Slot::Controller { ran, .. } = &mut self.state[*i]
            {
                *ran = Some(*p);
            }
        }
        let now = self.observe(&body.snapshot());
        let idle = predicates
            .0
            .iter()
            .all(|p| matches!(p, Predicate::Converged | Predicate::Absent));
        let moved = others.iter().any(|&i| now.0[i] != start.0[i]);
        (idle || moved || body.sim().time() - t0 > ACTION_LIMIT).then_some(now)
    }

    /// [`run_law`](Self::run_law) as an actor tree: a supervisor binds the law by URI on the
    /// node, cycles once per lockstep of the simulation, and is stopped when the action ends.
    fn run_law_live(&mut self, action: usize, body: &mut Body) -> Result<State, RunError> {
        let Act::Law { spec, .. } = &self.actions[action] else {
            unreachable!("a law action");
        };
        let spec = spec.clone();
        let Start {
            slots,
            others,
            state: start,
            t0,
        } = self.start_law(action, body)?;
        let live = body.live.as_mut().expect("the actor-tree path");
        live.laws += 1;
        let name = format!("episode-action-{}", live.laws);
        let (node, config) = (Arc::clone(&live.node), live.config);
        let mut law = live
            .rt
            .block_on(Law::start(node, &name, spec, config))
            .map_err(|e| RunError::Bind {
                schema: self.name.clone(),
                source: Box::new(SetLawError::Bind(e)),
            })?;
        let result = loop {
            // The supervisor's cycle on the robot's current clock.
            let now = body.sim().time();
            let live = body.live.as_ref().expect("the actor-tree path");
            let status = live.rt.block_on(async {
                tokio::time::timeout(CYCLE_WAIT, async {
                    loop {
                        let s = law.next_status().await?;
                        if s.time >= now - 1e-9 && !s.state.is_empty() {
                            return Some(s);
                        }
                    }
                })
                .await
            });
            let status = match status {
                Ok(Some(s)) => s,
                Ok(None) => break Err(RunError::Stopped(name)),
                Err(_) => break Err(RunError::Timeout(name)),
            };
            let predicates = status.state;
            live.host.step(STEPS_PER_CYCLE);
            if let Some(now) = self.after_cycle(&predicates, &slots, &others, &start, t0, body) {
                break Ok(now);
            }
        };
        let live = body.live.as_ref().expect("the actor-tree path");
        live.rt.block_on(law.stop());
        result
    }

    /// Runs the greedy policy until a goal or the action limit; remembers at a goal.
    fn run_greedy(&mut self, body: &mut Body) -> Result<State, RunError> {
        let all: Vec<usize> = (0..self.actions.len()).collect();
        let mut s = self.observe(&body.snapshot());
        for _ in 0..self.goals.max_actions {
            if self.goals.is_goal(&s) {
                break;
            }
            let a = self
                .table
                .greedy(&s, &all)
                .ok_or_else(|| RunError::NoActions(self.name.clone()))?;
            s = self.act(a, body)?;
        }
        if self.goals.is_goal(&s) {
            let snapshot = body.snapshot();
            self.remember(body, &snapshot);
        }
        Ok(s)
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
}

impl SchemaEnv {
    /// Binds `schema` (its resources named `<robot>/<name>`) and, through `lookup`, every schema
    /// it uses, to a simulated `kind`.
    pub fn new(
        kind: RobotKind,
        schema: &Schema,
        lookup: &dyn Fn(&str) -> Result<Schema, MemoryError>,
        placement: Placement,
    ) -> Result<Self, BindError> {
        let sim = Sim::new(kind, kind.default_world(), SimConfig::default())?;
        let all = sim.resources();
        let mut body = Body {
            sim: Arc::new(Mutex::new(sim)),
            live: None,
            kind,
            resources: ResourceSet::new(),
            values: BTreeMap::new(),
            searches: BTreeMap::new(),
            rng: ChaCha8Rng::seed_from_u64(0),
        };
        let program = Program::bind(schema, lookup, &mut body, &all, 0)?;
        Ok(Self {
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
        kind: RobotKind,
        schema: &Schema,
        lookup: &dyn Fn(&str) -> Result<Schema, MemoryError>,
        placement: Placement,
        link: &str,
    ) -> Result<Self, BindError> {
        let mut env = Self::new(kind, schema, lookup, placement)?;
        let node = Arc::new(Node::start(&NodeConfig::new(kind.name(), &[link], &[]))?);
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
            laws: 0,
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

    /// `schema` with its searches' memory replaced by what this environment has learned.
    pub fn with_memory(&self, schema: &Schema) -> Schema {
        let memory = self.memory();
        let mut out = schema.clone();
        for r in &mut out.references {
            let Ok(local) = contract::localize(&r.resource.name, self.body.kind.name()) else {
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
        let kind = self.body.kind;
        let config = SimConfig {
            seed,
            ..SimConfig::default()
        };
        let mut world = kind.default_world();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EA4C4);
        let p = self.placement;
        let (x, y) = (rng.gen_range(p.x.0..p.x.1), rng.gen_range(p.y.0..p.y.1));
        world
            .set_pose("red_ball", Isometry3::translation(x, y, p.z))
            .map_err(|e| SimError::Config(e.to_string()))?;
        self.past_steps += self.body.sim().steps();
        // In place: on the actor-tree path the robot's services serve whatever it holds.
        *self.body.sim() = Sim::new(kind, world, config)?;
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
            let snapshot = self.body.snapshot();
            self.program.remember(&mut self.body, &snapshot);
        }
        Ok(s)
    }
}

fn name(s: &str) -> ResourceName {
    ResourceName::new(s).expect("valid resource names")
}

fn state(text: &str) -> State {
    text.parse().expect("valid states")
}

fn pattern(text: &str) -> StatePattern {
    text.parse().expect("valid state patterns")
}

/// The SEARCHTRACK task: reach `1`, a little cost per action.
pub fn searchtrack_task() -> Task {
    Task {
        goals: vec![pattern("1")],
        goal_reward: 1.0,
        step_reward: -0.1,
        max_actions: 8,
    }
}

/// Whether a table's greedy policy is SEARCHTRACK's optimal one: search while the ball is not in
/// view, track once it is.
pub fn searchtrack_optimal(table: &Table) -> bool {
    table.greedy(&state("-"), &[0, 1]) == Some(0) && table.greedy(&state("X"), &[0, 1]) == Some(1)
}

/// SEARCHTRACK, not yet learned, on `kind`'s `camera` (`left_camera`, `right_camera`, uBot-5's
/// `camera`). Its state is the predicate of `track = hooke(<camera>.red, centre, head)`; its
/// actions are `search`, Hooke's law on the head's joints to a `glance` drawn where the red cue
/// was centred before (uniformly over the table's span while there are none), and `track`.
///
/// A camera the robot does not have (or a name no resource can have) is refused, naming the
/// robot's cameras.
pub fn searchtrack_schema(kind: RobotKind, camera: &str) -> Result<Schema, BindError> {
    let node = kind.name();
    let sim = Sim::new(kind, kind.default_world(), SimConfig::default())?;
    let cue = ResourceName::new(format!("{camera}.red")).ok().filter(|n| {
        sim.resources()
            .get(n)
            .is_some_and(|r| r.role == Role::Feedback)
    });
    if cue.is_none() {
        let cameras: Vec<String> = sim
            .resources()
            .resources()
            .iter()
            .filter(|r| r.role == Role::Feedback)
            .filter_map(|r| r.name.as_str().strip_suffix(".red").map(str::to_string))
            .collect();
        return Err(BindError::Camera {
            camera: camera.to_string(),
            robot: node,
            cameras,
        });
    }
    let law = |t: &str| learning_law(syntax::parse(t).expect("a checked camera's laws parse"));
    let track = law(&format!(
        "hooke({node}/{camera}.red, {node}/centre, {node}/head)"
    ));
    let reference =
        |n: &str, ty: SignalType| Resource::new(name(&format!("{node}/{n}")), Role::Reference, ty);
    Ok(Schema {
        version: SCHEMA_VERSION,
        name: "searchtrack".into(),
        state: vec![Element::Controller {
            controller: track.controllers[0].controller.clone(),
        }],
        actions: vec![
            Action::Law {
                name: "search".into(),
                law: law(&format!(
                    "hooke({node}/head.joints, {node}/glance, {node}/head)"
                )),
            },
            Action::Law {
                name: "track".into(),
                law: track,
            },
        ],
        goals: searchtrack_task().goals,
        references: vec![
            Reference {
                resource: reference(
                    "centre",
                    SignalType::Heading {
                        frame: HeadingFrame::ImagePlane,
                    },
                ),
                value: Some(vec![0.0, 0.0]),
                search: None,
            },
            Reference {
                resource: reference("glance", SignalType::configuration("pan_tilt", 2)),
                value: None,
                search: Some(Search {
                    remember: name(&format!("{node}/head.joints")),
                    lower: vec![-0.9, 0.6],
                    upper: vec![0.9, 1.3],
                    spread: 0.1,
                    recall: 0.8,
                    memory: Vec::new(),
                }),
            },
        ],
        table: Table::new(2),
        provenance: blank_provenance(kind),
    })
}

fn blank_provenance(kind: RobotKind) -> Provenance {
    Provenance {
        robot: kind.name().into(),
        seed: 0,
        episodes: 0,
        config: LearnConfig::default(),
        transferred_from: None,
    }
}

/// The REACHGRAB task: the grasp converged, a little cost per action.
pub fn reachgrab_task() -> Task {
    Task {
        goals: vec![pattern("**1")],
        goal_reward: 1.0,
        step_reward: -0.1,
        max_actions: 8,
    }
}

/// A law of a schema these tasks learn: the plain quiescence threshold, without the hysteresis
/// live laws have by default (`release = 1`). With the hysteresis REACHGRAB learned more slowly
/// (`cb demo`, 2026-12-15, 20 seeds: median 65 episodes until the greedy policy is optimal and 7
/// runs never, against 24 and 5 without), and learning that converges every time is issue 15's
/// to settle. The setting is in each law, so a stored schema carries it.
fn learning_law(mut law: ControlLaw) -> ControlLaw {
    law.settings.predicates.release = 1.0;
    law
}

/// REACHGRAB, not yet learned, on Dexter's right arm and hand, using the stored schema
/// `searchtrack`. Its state is `(p_searchtrack, p_reach, p_grab)`, as in the paper's Fig. 6.
/// Its actions are assembled: every legal Hooke's-law primitive over the chosen resources (reach
/// `hooke(right_hand.position, stereo.red, right_arm)` and grab
/// `hooke(right_hand.contact, grip, right_hand)`), their subject-to compositions up to `depth`,
/// and `searchtrack` as a temporally extended action. The grip reference is 1 N on each finger.
pub fn reachgrab_schema(depth: usize) -> Result<Schema, BindError> {
    let kind = RobotKind::Dexter;
    let node = kind.name();
    let sim = Sim::new(kind, kind.default_world(), SimConfig::default())?;
    let all = sim.resources();
    let mut own = ResourceSet::new();
    for n in [
        "right_hand.position",
        "stereo.red",
        "right_arm",
        "right_hand.contact",
        "right_hand",
    ] {
        let r = all.get(&name(n)).ok_or_else(|| BindError::Missing {
            schema: "reachgrab".into(),
            name: n.to_string(),
            robot: node,
        })?;
        own.add(r.clone())?;
    }
    for (s, e) in [
        ("right_hand.position", "right_arm"),
        ("right_hand.contact", "right_hand"),
    ] {
        own.declare_jacobian(&name(s), &name(e))?;
    }
    let mut chosen = contract::qualify(&own, node)?;
    let grip = Resource::new(
        name(&format!("{node}/grip")),
        Role::Reference,
        SignalType::Contact { points: 3 },
    );
    chosen.add(grip.clone())?;
    let primitives = chosen.legal_controllers(&[PotentialKind::Hooke]);
    let named: Vec<(String, ControllerSpec)> = primitives
        .iter()
        .map(|c| {
            let n = if c.effector.as_str().ends_with("arm") {
                "reach"
            } else {
                "grab"
            };
            (n.to_string(), c.clone())
        })
        .collect();
    let mut actions = vec![Action::Schema {
        name: "searchtrack".into(),
    }];
    actions.extend(
        assembler::compositions(&named, depth, &chosen)
            .into_iter()
            .map(|(name, law)| Action::Law {
                name,
                law: learning_law(law),
            }),
    );
    let mut state = vec![Element::Schema {
        name: "searchtrack".into(),
    }];
    state.extend(named.iter().map(|(_, c)| Element::Controller {
        controller: c.clone(),
    }));
    Ok(Schema {
        version: SCHEMA_VERSION,
        name: "reachgrab".into(),
        table: Table::new(actions.len()),
        state,
        actions,
        goals: reachgrab_task().goals,
        references: vec![Reference {
            resource: grip,
            value: Some(vec![1.0; 3]),
            search: None,
        }],
        provenance: blank_provenance(kind),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_actors::assembler::{greedy_episode, train};

    fn searchtrack_env() -> SchemaEnv {
        SchemaEnv::new(
            RobotKind::Dexter,
            &searchtrack_schema(RobotKind::Dexter, "left_camera").unwrap(),
            &|n| Err(MemoryError::Missing(n.to_string())),
            Placement::DEXTER_TABLE,
        )
        .unwrap()
    }

    /// SEARCHTRACK learned from `seed` for `episodes` on the direct path: its environment and
    /// the schema, with what its search remembers.
    fn learned_searchtrack(seed: u64, episodes: usize) -> (SchemaEnv, Schema) {
        let mut env = searchtrack_env();
        let (table, _) = train(
            &mut env,
            LearnConfig::default(),
            &searchtrack_task(),
            seed,
            episodes,
            &[],
            &searchtrack_optimal,
            |_, _| {},
        )
        .unwrap();
        let schema = Schema {
            table,
            ..env.with_memory(&searchtrack_schema(RobotKind::Dexter, "left_camera").unwrap())
        };
        (env, schema)
    }

    #[test]
    fn searchtrack_is_learned_on_dexter_and_repeats_for_a_seed() {
        let task = searchtrack_task();
        let run = |env: &mut SchemaEnv, episodes| {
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
        let mut env = searchtrack_env();
        let (table, curve) = run(&mut env, 8);
        assert!(searchtrack_optimal(&table), "{table:?}");
        assert!(
            curve.episodes_to_optimal_policy().is_some(),
            "{:?}",
            curve.optimal
        );
        assert!(!env.memory()["glance"].is_empty(), "search remembers");
        let first = run(&mut searchtrack_env(), 3);
        let second = run(&mut searchtrack_env(), 3);
        assert_eq!(first, second, "bit for bit");
    }

    #[test]
    fn reachgrab_uses_searchtrack_and_is_learned() {
        let (_, searchtrack) = learned_searchtrack(1, 10);
        let schema = reachgrab_schema(2).unwrap();
        let names: Vec<&str> = schema.actions.iter().map(Action::name).collect();
        assert_eq!(
            names,
            [
                "searchtrack",
                "reach",
                "grab",
                "grab <| reach",
                "reach <| grab"
            ]
        );
        let lookup = |n: &str| {
            (n == "searchtrack")
                .then(|| searchtrack.clone())
                .ok_or_else(|| MemoryError::Missing(n.to_string()))
        };
        let mut env =
            SchemaEnv::new(RobotKind::Dexter, &schema, &lookup, Placement::DEXTER_REACH).unwrap();
        let task = reachgrab_task();
        let (table, _) = train(
            &mut env,
            LearnConfig::default(),
            &task,
            3,
            30,
            &[],
            &|_| false,
            |_, _| {},
        )
        .unwrap();
        let all: Vec<usize> = (0..schema.actions.len()).collect();
        assert_eq!(
            table.greedy(&state("X--"), &all),
            Some(0),
            "SEARCHTRACK first"
        );
        let reached = (0..10)
            .filter(|&k| {
                greedy_episode(&mut env, &table, &task, 500 + k)
                    .unwrap()
                    .reached
            })
            .count();
        assert!(reached >= 5, "{reached} of 10");
    }

    #[test]
    fn episodes_as_actor_trees_are_the_direct_episodes_bit_for_bit() {
        let (mut direct, schema) = learned_searchtrack(2, 8);
        let link = cb_testkit::socket("tasks");
        let mut live = SchemaEnv::with_actors(
            RobotKind::Dexter,
            &schema,
            &|n| Err(MemoryError::Missing(n.to_string())),
            Placement::DEXTER_TABLE,
            &link,
        )
        .unwrap();
        let task = searchtrack_task();
        let reached = (0..3)
            .filter(|&k| {
                let live = greedy_episode(&mut live, &schema.table, &task, 40 + k).unwrap();
                let direct = greedy_episode(&mut direct, &schema.table, &task, 40 + k).unwrap();
                assert_eq!(live, direct, "the same episode, bit for bit");
                live.reached
            })
            .count();
        assert_eq!(
            reached, 3,
            "every episode through supervisors reached the goal"
        );
        assert!(live.total_steps() > 0);
        drop(live);
    }

    #[test]
    fn a_schema_that_names_what_the_robot_lacks_is_refused() {
        let none = |n: &str| Err(MemoryError::Missing(n.to_string()));
        for (kind, schema, placement, expected) in [
            (
                RobotKind::Ubot5,
                searchtrack_schema(RobotKind::Dexter, "left_camera").unwrap(),
                Placement::UBOT5_TABLE,
                "not on node `ubot5`",
            ),
            (
                RobotKind::Dexter,
                reachgrab_schema(2).unwrap(),
                Placement::DEXTER_REACH,
                "uses `searchtrack`: no schema `searchtrack` in the store",
            ),
        ] {
            let err = SchemaEnv::new(kind, &schema, &none, placement).unwrap_err();
            assert!(err.to_string().contains(expected), "{err}");
        }
        // Issue 14's defect: a camera name that is not a name panicked, and one the robot lacks
        // was taken.
        for camera in ["no_camera", "left camera!", "head"] {
            let err = searchtrack_schema(RobotKind::Dexter, camera).unwrap_err();
            assert!(
                err.to_string()
                    .contains(&format!("dexter has no camera `{camera}` that sees hues; its cameras: left_camera, right_camera")),
                "{err}"
            );
        }
        assert!(searchtrack_schema(RobotKind::Ubot5, "camera").is_ok());
        // A schema that uses itself.
        let mut looped = searchtrack_schema(RobotKind::Dexter, "left_camera").unwrap();
        looped.name = "loop".into();
        looped.actions.push(Action::Schema {
            name: "loop".into(),
        });
        looped.table = Table::new(3);
        let again = looped.clone();
        let err = SchemaEnv::new(
            RobotKind::Dexter,
            &looped,
            &|_| Ok(again.clone()),
            Placement::DEXTER_TABLE,
        )
        .unwrap_err();
        assert!(err.to_string().contains("too deep"), "{err}");
    }
}
