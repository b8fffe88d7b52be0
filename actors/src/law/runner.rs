//! One law's control cycle against services: bind, gather, step, command, restart.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use cb_runtime::node::{Node, NodeError};
use cb_runtime::wire::Operation;
use cb_services::control::StepError;
use cb_services::kinematics::JointRange;
use cb_services::{
    BoundLaw, ControlLaw, ControllerSpec, Resource, ResourceName, ResourceSet, Role, Signal,
    SignalType, State, Step,
};
use serde_json::Value;
use tokio::task::JoinSet;

use super::{BindError, Bound, LawConfig, Snapshot};
use crate::contract::{self, Address, Command, EffectorStatus, SensorState, ServiceKind};
use crate::syntax;

/// What reading one resource gave.
enum Read {
    Sensor(SensorState),
    Effector(EffectorStatus),
    /// Lost: no answer, an error reply, or a timeout.
    Lost,
    /// An answer that breaks the contract.
    Broken(String),
}

/// The outcome of one cycle.
#[derive(Clone, Debug, PartialEq)]
pub enum Cycle {
    /// The law stepped and its commands were sent.
    Stepped(Step),
    /// The robot's clock has not moved since the last cycle: nothing to do.
    Idle,
    /// Some controllers failed; see the module documentation for what was done.
    Failed {
        controllers: Vec<ControllerSpec>,
        error: String,
    },
}

/// One law's control cycle against services (see the module documentation).
#[derive(Debug)]
pub struct LawRunner {
    node: Arc<Node>,
    config: LawConfig,
    bound: BoundLaw,
    resources: Vec<Bound>,
    set: ResourceSet,
    last_time: Option<f64>,
    cycle: u64,
    restarts: Vec<u32>,
    clean_cycles: u64,
    removed: Vec<String>,
    /// Every controller was removed by the restart limit.
    failed: bool,
}

impl LawRunner {
    /// Resolves the law's resources and type-checks it.
    pub async fn bind(
        node: Arc<Node>,
        law: ControlLaw,
        config: LawConfig,
    ) -> Result<Self, BindError> {
        let (set, resources) = resolve(&node, &law, config.bind_timeout).await?;
        let n = law.controllers.len();
        let bound = BoundLaw::bind(law, &set)?;
        Ok(Self {
            node,
            config,
            bound,
            resources,
            set,
            last_time: None,
            cycle: 0,
            restarts: vec![0; n],
            clean_cycles: 0,
            removed: Vec::new(),
            failed: false,
        })
    }

    pub fn law(&self) -> &ControlLaw {
        self.bound.law()
    }

    /// The typed resources the law is bound to.
    pub fn resources(&self) -> &ResourceSet {
        &self.set
    }

    pub fn restarts(&self) -> &[u32] {
        &self.restarts
    }

    /// Controllers removed by the restart limit, with their last error.
    pub fn removed(&self) -> &[String] {
        &self.removed
    }

    /// Whether every controller was removed by the restart limit (the law cannot go on).
    pub fn is_failed(&self) -> bool {
        self.failed
    }

    /// The robot clock at the last cycle that stepped.
    pub fn time(&self) -> Option<f64> {
        self.last_time
    }

    pub fn cycles(&self) -> u64 {
        self.cycle
    }

    /// Replaces the law between cycles (controllers added, reordered, removed); controllers that
    /// stay keep their `phidot` history and restart counts. On error the old law keeps running.
    pub async fn rebind(&mut self, law: ControlLaw) -> Result<(), BindError> {
        let (set, resources) = resolve(&self.node, &law, self.config.bind_timeout).await?;
        let old: Vec<ControllerSpec> = self.specs();
        self.bound.rebind(law, &set)?;
        self.restarts = self
            .specs()
            .iter()
            .map(|s| {
                old.iter()
                    .position(|o| o == s)
                    .map_or(0, |i| self.restarts[i])
            })
            .collect();
        self.set = set;
        self.resources = resources;
        Ok(())
    }

    fn specs(&self) -> Vec<ControllerSpec> {
        self.bound
            .law()
            .controllers
            .iter()
            .map(|e| e.controller.clone())
            .collect()
    }

    /// Reads every resource at once, each under the call timeout.
    async fn gather(&self) -> Vec<(Bound, Read)> {
        let mut set = JoinSet::new();
        for (i, b) in self.resources.iter().enumerate() {
            let node = Arc::clone(&self.node);
            let (uri, role, timeout) = (b.uri.clone(), b.role, self.config.call_timeout);
            set.spawn(async move {
                let reply = tokio::time::timeout(timeout, node.call(&uri, Operation::Get)).await;
                let read = match reply {
                    Ok(Ok(value)) => decode(role, value),
                    Ok(Err(e)) => {
                        tracing::debug!(%uri, "lost: {e}");
                        Read::Lost
                    }
                    Err(_) => Read::Lost,
                };
                (i, read)
            });
        }
        let mut reads: Vec<Option<Read>> = (0..self.resources.len()).map(|_| None).collect();
        while let Some(done) = set.join_next().await {
            if let Ok((i, read)) = done {
                reads[i] = Some(read);
            }
        }
        self.resources
            .iter()
            .cloned()
            .zip(reads.into_iter().map(|r| r.unwrap_or(Read::Lost)))
            .collect()
    }

    /// Runs one cycle: gather, step, command. Failures are the cycle's outcome
    /// ([`Cycle::Failed`]), handled by the restart strategy, not errors of the call.
    pub async fn cycle(&mut self) -> Cycle {
        let reads = self.gather().await;
        let mut snapshot = Snapshot::default();
        let mut time: Option<f64> = None;
        let mut broken: Vec<(ResourceName, String)> = Vec::new();
        for (b, read) in reads {
            match read {
                Read::Sensor(s) => {
                    if let Some(st) = s.time {
                        time = Some(time.map_or(st, |t: f64| t.max(st)));
                    }
                    if let Err(reason) = self.take_sensor(&b, s, &mut snapshot) {
                        broken.push((b.name().clone(), reason));
                    }
                }
                Read::Effector(e) => {
                    time = Some(time.map_or(e.time, |t: f64| t.max(e.time)));
                    match effector_state(&e) {
                        Ok(state) => {
                            snapshot.effectors.insert(b.name().clone(), state);
                        }
                        Err(reason) => broken.push((b.name().clone(), reason.to_string())),
                    }
                }
                Read::Broken(reason) => broken.push((b.name().clone(), reason)),
                Read::Lost => {}
            }
        }
        if let Some((name, reason)) = broken.into_iter().next() {
            let error = format!("`{name}`: {reason}");
            return self.fail(Some(&name), error).await;
        }
        // Step with the robot's clock; a clock that went back is a robot that restarted.
        let dt = match (time, self.last_time) {
            (Some(t), Some(last)) if t == last => return Cycle::Idle,
            (Some(t), Some(last)) if t > last => t - last,
            _ => self.config.period.as_secs_f64(),
        };
        if time.is_some() {
            self.last_time = time;
        }
        let step = match self.bound.step(&snapshot, dt) {
            Ok(step) => step,
            Err(e) => {
                let name = match &e {
                    StepError::Plant { name, .. } => Some(name.clone()),
                    _ => None,
                };
                return self.fail(name.as_ref(), e.to_string()).await;
            }
        };
        self.cycle += 1;
        self.clean_cycles += 1;
        if self.clean_cycles >= self.config.restart_window {
            self.restarts.iter_mut().for_each(|r| *r = 0);
        }
        self.command(&step).await;
        Cycle::Stepped(step)
    }

    fn take_sensor(
        &self,
        b: &Bound,
        s: SensorState,
        snapshot: &mut Snapshot,
    ) -> Result<(), String> {
        let Some(values) = s.value else {
            return Ok(());
        };
        let signal = Signal::new(s.ty, values).map_err(|e| e.to_string())?;
        snapshot.signals.insert(b.name().clone(), signal);
        for block in s.jacobians {
            let effector = b
                .address
                .sibling(&block.effector)
                .map_err(|e| e.to_string())?;
            let j = block.jacobian.to_dmatrix().map_err(|e| e.to_string())?;
            snapshot
                .jacobians
                .insert((b.name().clone(), effector.name().clone()), j);
        }
        Ok(())
    }

    /// Sends each effector its command, all at once; an effector that does not take it holds by
    /// its watchdog.
    async fn command(&self, step: &Step) {
        let mut set = JoinSet::new();
        for cmd in &step.commands {
            let Some(b) = self.resources.iter().find(|b| b.name() == &cmd.effector) else {
                continue;
            };
            let node = Arc::clone(&self.node);
            let uri = b.uri.clone();
            let patch = serde_json::to_value(Command {
                command: cmd.position.clone(),
            })
            .expect("commands serialize");
            let timeout = self.config.call_timeout;
            set.spawn(async move {
                let op = Operation::Update { patch };
                match tokio::time::timeout(timeout, node.call(&uri, op)).await {
                    Ok(Ok(_)) => {}
                    Ok(Err(e)) => tracing::debug!(%uri, "command not taken: {e}"),
                    Err(_) => tracing::debug!(%uri, "command timed out"),
                }
            });
        }
        while set.join_next().await.is_some() {}
    }

    /// Commands every reachable effector to stay where it is (a clean stop).
    pub async fn hold(&self) {
        let reads = self.gather().await;
        let commands = reads
            .into_iter()
            .filter_map(|(b, r)| match r {
                Read::Effector(e) => Some(cb_services::control::EffectorCommand {
                    effector: b.name().clone(),
                    position: e.position,
                }),
                _ => None,
            })
            .collect();
        let step = Step {
            commands,
            controllers: Vec::new(),
            state: State(Vec::new()),
        };
        self.command(&step).await;
    }

    /// One-for-one: the controllers that use `name` (all of them when `None`) are restarted or,
    /// past the limit, removed.
    async fn fail(&mut self, name: Option<&ResourceName>, error: String) -> Cycle {
        self.clean_cycles = 0;
        let specs = self.specs();
        let failed: Vec<usize> = (0..specs.len())
            .filter(|&i| name.is_none_or(|n| uses(&specs[i], n)))
            .collect();
        tracing::warn!(%error, failed = failed.len(), "controllers failed");
        let mut keep = Vec::new();
        for (i, entry) in self.bound.law().controllers.iter().enumerate() {
            if failed.contains(&i) {
                self.restarts[i] += 1;
                if self.restarts[i] > self.config.max_restarts {
                    self.removed.push(format!(
                        "{}: {error}",
                        syntax::print_controller(&entry.controller)
                    ));
                    continue;
                }
            }
            keep.push(entry.clone());
        }
        let outcome = Cycle::Failed {
            controllers: failed.iter().map(|&i| specs[i].clone()).collect(),
            error: error.clone(),
        };
        if keep.is_empty() {
            self.failed = true;
            return outcome;
        }
        let mut law = self.bound.law().clone();
        law.controllers = keep;
        if let Err(e) = self.rebind(law).await {
            tracing::warn!("restart: cannot bind again yet: {e}");
        }
        outcome
    }
}

fn uses(spec: &ControllerSpec, name: &ResourceName) -> bool {
    &spec.feedback == name || spec.reference.as_ref() == Some(name) || &spec.effector == name
}

fn decode(role: Role, value: Value) -> Read {
    match role {
        Role::Effector => match serde_json::from_value::<EffectorStatus>(value) {
            Ok(e) => Read::Effector(e),
            Err(e) => Read::Broken(format!("not an effector state: {e}")),
        },
        Role::Feedback | Role::Reference => match serde_json::from_value::<SensorState>(value) {
            Ok(s) => Read::Sensor(s),
            Err(e) => Read::Broken(format!("not a sensor state: {e}")),
        },
    }
}

pub(super) fn effector_state(
    e: &EffectorStatus,
) -> Result<(Vec<f64>, Vec<JointRange>), contract::ShapeError> {
    let ranges = e
        .ranges
        .iter()
        .map(|r| r.to_range())
        .collect::<Result<Vec<_>, _>>()?;
    Ok((e.position.clone(), ranges))
}

/// Finds each resource of `law`, reads its type, and builds the resource set it binds against.
async fn resolve(
    node: &Arc<Node>,
    law: &ControlLaw,
    timeout: Duration,
) -> Result<(ResourceSet, Vec<Bound>), BindError> {
    let mut wanted: BTreeMap<ResourceName, Role> = BTreeMap::new();
    for e in &law.controllers {
        let c = &e.controller;
        wanted.entry(c.feedback.clone()).or_insert(Role::Feedback);
        if let Some(r) = &c.reference {
            wanted.entry(r.clone()).or_insert(Role::Reference);
        }
        wanted.entry(c.effector.clone()).or_insert(Role::Effector);
    }
    let mut set = ResourceSet::new();
    let mut bound = Vec::new();
    let mut maps: Vec<(ResourceName, ResourceName)> = Vec::new();
    for (name, role) in wanted {
        let address = Address::parse(&name)?;
        // A reference may be a sensor too (a triangulated position), and feedback a reference.
        let kinds: &[ServiceKind] = match role {
            Role::Effector => &[ServiceKind::Effector],
            Role::Feedback => &[ServiceKind::Sensor, ServiceKind::Reference],
            Role::Reference => &[ServiceKind::Reference, ServiceKind::Sensor],
        };
        // A resource must answer within the bind timeout; a peer that has just connected may
        // need a few tries before its queries are routed.
        let deadline = tokio::time::Instant::now() + timeout;
        let mut found = None;
        'search: loop {
            for &k in kinds {
                let uri = address.uri(k);
                match tokio::time::timeout_at(deadline, node.call(&uri, Operation::Get)).await {
                    Ok(Ok(value)) => {
                        found = Some((k, uri, value));
                        break 'search;
                    }
                    Ok(Err(NodeError::NotFound(_))) => continue,
                    Err(_) => break 'search,
                    Ok(Err(e)) => return Err(e.into()),
                }
            }
            if tokio::time::Instant::now() >= deadline {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let Some((k, uri, value)) = found else {
            let uri = address.uri(kinds[0]);
            let known = known(node, address.node().as_str(), kinds[0]).await;
            return Err(BindError::Unknown {
                name,
                kind: kinds[0],
                uri,
                known,
            });
        };
        let bad = |reason: String| BindError::Contract {
            uri: uri.clone(),
            kind: k,
            reason,
        };
        let ty: SignalType = match decode(role, value) {
            Read::Sensor(s) => {
                for effector in &s.maps {
                    let e = address.sibling(effector).map_err(|e| bad(e.to_string()))?;
                    maps.push((name.clone(), e.name().clone()));
                }
                s.ty
            }
            Read::Effector(e) => e.ty,
            Read::Broken(reason) => return Err(bad(reason)),
            Read::Lost => return Err(bad("no state".into())),
        };
        set.add(Resource::new(name.clone(), role, ty))
            .map_err(|e| bad(e.to_string()))?;
        bound.push(Bound { address, uri, role });
    }
    for (sensor, effector) in maps {
        if set.get(&effector).is_some() {
            set.declare_jacobian(&sensor, &effector)
                .expect("both resources are in the set");
        }
    }
    Ok((set, bound))
}

/// The names of the `kind` services on `node`, for an error message.
async fn known(node: &Node, on: &str, kind: ServiceKind) -> Vec<String> {
    let filter = cb_runtime::node::Filter {
        kind: Some(kind.to_string()),
        ..Default::default()
    };
    match node.lookup(&filter).await {
        Ok(infos) => infos
            .into_iter()
            .filter(|i| i.uri.node.as_str() == on)
            .filter_map(|i| Some(format!("{} ({})", Address::of(&i.uri).ok()?, i.ty)))
            .collect(),
        Err(_) => Vec::new(),
    }
}
