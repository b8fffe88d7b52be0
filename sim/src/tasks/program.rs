//! A schema bound to a body and run: its state from its controllers' predicates and the
//! schemas it uses, its actions (laws run until quiescence, a change or the time limit; schemas
//! run greedily), its searched references.

use super::*;
use cb_actors::spec::MAX_ACTION_LIMIT;
use cb_services::learn::Convergence;
use cb_services::learn::convergence;

#[derive(Debug)]
pub(super) enum Slot {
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
pub(super) enum Act {
    Law {
        law: Box<BoundLaw>,
        /// The law as the schema names it (`<robot>/<name>`), for the actor-tree path.
        spec: ControlLaw,
        /// For each controller of the law, the state slot it is (if any).
        slots: Vec<Option<usize>>,
        /// The searched references its controllers use.
        draws: Vec<ResourceName>,
        /// How long it may run (simulated seconds).
        limit: f64,
    },
    Schema {
        sub: usize,
    },
}

/// Where a law action started: the state slots its controllers are, the others, the state and
/// the robot's clock.
pub(super) struct Start {
    slots: Vec<Option<usize>>,
    others: Vec<usize>,
    state: State,
    t0: f64,
    /// The action's time limit (simulated seconds).
    limit: f64,
}

/// One schema bound to the body.
#[derive(Debug)]
pub(super) struct Program {
    pub(super) name: String,
    pub(super) goals: Task,
    pub(super) table: Table,
    /// When this schema's own predicate reads converged.
    pub(super) convergence: Convergence,
    pub(super) state: Vec<Slot>,
    pub(super) actions: Vec<Act>,
    pub(super) subs: Vec<Program>,
    /// The searched references this schema defines (remembered at its goals).
    pub(super) searches: Vec<ResourceName>,
}

pub(super) fn present(spec: &ControllerSpec, plant: &Snapshot) -> bool {
    plant.signal(&spec.feedback).is_some()
        && spec
            .reference
            .as_ref()
            .is_none_or(|r| plant.signal(r).is_some())
}

impl Program {
    pub(super) fn bind(
        schema: &Schema,
        lookup: &dyn Fn(&str) -> Result<Schema, MemoryError>,
        body: &mut Body,
        all: &ResourceSet,
        depth: usize,
    ) -> Result<Self, BindError> {
        if depth > cb_actors::memory::MAX_DEPTH {
            return Err(BindError::Depth(schema.name.clone()));
        }
        let model = body.model.clone();
        let node = model.name();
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
                        robot: node.to_string(),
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
                robot: node.to_string(),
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
                Action::Law { name, law, limit } => {
                    let limit = match *limit {
                        None => ACTION_LIMIT,
                        Some(l) if l > 0.0 && l <= MAX_ACTION_LIMIT => l,
                        Some(l) => {
                            return Err(BindError::Law {
                                schema: schema.name.clone(),
                                action: name.clone(),
                                reason: format!(
                                    "its limit must be above 0 and at most {MAX_ACTION_LIMIT} \
                                     simulated seconds, got {l}"
                                ),
                            });
                        }
                    };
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
                        limit,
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
            convergence: schema.convergence,
            state,
            actions,
            subs,
            searches,
        })
    }

    /// Forgets what ran: a new episode.
    pub(super) fn reset(&mut self) {
        for s in &mut self.state {
            match s {
                Slot::Controller { ran, .. } => *ran = None,
                Slot::Schema { ran, .. } => *ran = false,
            }
        }
        self.subs.iter_mut().for_each(Program::reset);
    }

    pub(super) fn observe(&self, plant: &Snapshot) -> State {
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
    pub(super) fn predicate(&self, plant: &Snapshot) -> Predicate {
        let s = self.observe(plant);
        convergence::predicate(&self.table, |s| self.goals.is_goal(s), &s, self.convergence)
    }

    /// Remembers, for each search this schema defines, the value its feedback has now.
    pub(super) fn remember(&self, body: &mut Body, plant: &Snapshot) {
        for name in &self.searches {
            if let Some(search) = body.searches.get_mut(name)
                && let Some(v) = plant.signal(&search.remember)
            {
                search.remember(v.values().to_vec());
            }
        }
    }

    pub(super) fn act(&mut self, action: usize, body: &mut Body) -> Result<State, RunError> {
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

    pub(super) fn run_law(&mut self, action: usize, body: &mut Body) -> Result<State, RunError> {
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
            limit,
        } = self.start_law(action, body)?;
        let dt = body.dt();
        // After the first cycle, `after_cycle` has read the snapshot since the robot stepped,
        // and nothing changes before the next cycle: that is the one the law steps on.
        let mut read = true;
        loop {
            let step = if read {
                law.step(&*body.snapshot(), dt)?
            } else {
                law.step(&*body.last_snapshot(), dt)?
            };
            read = false;
            {
                let mut sim = body.sim();
                for c in &step.commands {
                    sim.command(&c.effector, &c.position)?;
                }
                sim.step(STEPS_PER_CYCLE);
            }
            if let Some(now) =
                self.after_cycle(&step.state, &slots, &others, &start, (t0, limit), body)
            {
                hold(&law, body)?;
                return Ok(now);
            }
        }
    }

    /// Starts a law action: draws its searched references, and notes where it starts from.
    pub(super) fn start_law(&self, action: usize, body: &mut Body) -> Result<Start, RunError> {
        let Act::Law {
            slots,
            draws,
            limit,
            ..
        } = &self.actions[action]
        else {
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
            limit: *limit,
        })
    }

    /// Takes the predicates a law's cycle reported; the state reached when the action ends here
    /// (nothing in the law active, another state element changed, or the time limit).
    pub(super) fn after_cycle(
        &mut self,
        predicates: &State,
        slots: &[Option<usize>],
        others: &[usize],
        start: &State,
        (t0, limit): (f64, f64),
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
        (idle || moved || body.sim().time() - t0 > limit).then_some(now)
    }

    /// [`run_law`](Self::run_law) as an actor tree: the episode's supervisor starts the
    /// action's law supervisor (it binds the law by URI on the node), which cycles once per
    /// lockstep of the simulation, and stops it when the action ends.
    pub(super) fn run_law_live(
        &mut self,
        action: usize,
        body: &mut Body,
    ) -> Result<State, RunError> {
        let Act::Law { spec, .. } = &self.actions[action] else {
            unreachable!("a law action");
        };
        let spec = spec.clone();
        let Start {
            slots,
            others,
            state: start,
            t0,
            limit,
        } = self.start_law(action, body)?;
        let live = body.live.as_mut().expect("the actor-tree path");
        let (node, config) = (Arc::clone(&live.node), live.config);
        let (index, name) = live
            .rt
            .block_on(live.episode.start_action(node, spec, config))
            .map_err(|e| RunError::Bind {
                schema: self.name.clone(),
                source: Box::new(SetLawError::Bind(e)),
            })?;
        let result = loop {
            // The supervisor's cycle on the robot's current clock.
            let now = body.sim().time();
            let live = body.live.as_mut().expect("the actor-tree path");
            let law = live.episode.action(index);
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
            if let Some(now) =
                self.after_cycle(&predicates, &slots, &others, &start, (t0, limit), body)
            {
                break Ok(now);
            }
        };
        let live = body.live.as_mut().expect("the actor-tree path");
        live.rt.block_on(live.episode.end_action(index));
        result
    }

    /// Runs the greedy policy until a goal or the action limit; remembers at a goal.
    pub(super) fn run_greedy(&mut self, body: &mut Body) -> Result<State, RunError> {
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
            let snapshot = body.fresh_snapshot();
            self.remember(body, &snapshot);
        }
        Ok(s)
    }
}

/// Each effector of `law` told to stay where it is, as a stopped supervisor does (the next law
/// may leave it alone: a head that tracked holds while an arm reaches).
fn hold(law: &BoundLaw, body: &Body) -> Result<(), RunError> {
    let mut sim = body.sim();
    let mut done: Vec<&ResourceName> = Vec::new();
    for e in &law.law().controllers {
        let effector = &e.controller.effector;
        if done.contains(&effector) {
            continue;
        }
        done.push(effector);
        if let Some(status) = sim.effector(effector) {
            sim.command(effector, &status.position)?;
        }
    }
    Ok(())
}
