//! What the network serves, as the console shows it: the resources with their types and
//! Jacobian mappings, the potentials, the nodes with a law manager, the running laws, and each
//! law's latest status.
//!
//! A refresher looks the network up twice a second. A resource's type and mappings are read
//! once (a `get`) when it appears; one that is missing from two lookups in a row is gone (a
//! lookup just after a peer connects may miss some). Each law found is followed through its
//! status notifications, passed on at most [`STATUS_RATE`] times a second (a law cycles once
//! per frame of its robot) and at every change of phase or state. While a page listens, each
//! robot's scene (its chains, the bodies around it, what its cameras see) is read ten times a
//! second.

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use cb_actors::contract::{Address, EffectorStatus, SensorState, ServiceKind};
use cb_runtime::node::{Filter, Node, Subscription};
use cb_runtime::wire::{Operation, Uri};
use cb_services::{PotentialKind, Resource, ResourceName, ResourceSet, Role, SignalType};
use serde::Serialize;
use tokio::sync::{broadcast, watch};

/// How often the network is looked up.
const REFRESH: Duration = Duration::from_millis(500);
/// How often the robots' scenes are read while a page listens.
const SCENE_PERIOD: Duration = Duration::from_millis(100);
/// Statuses passed on per law and second, besides every change of phase or state.
pub const STATUS_RATE: u32 = 25;
/// Robot seconds between two samples of a law's potentials.
const SAMPLE: f64 = 0.005;
/// Samples kept between two statuses passed on, at most.
const MAX_SAMPLES: usize = 2000;

/// One resource: its address (`<node>/<name>`), role and type.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ResourceView {
    pub name: String,
    pub role: Role,
    #[serde(rename = "type")]
    pub ty: String,
    /// The effectors (full names) its Jacobian is declared for.
    pub maps: Vec<String>,
    #[serde(skip)]
    pub signal: SignalType,
}

/// What the page's boxes are filled from.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Snapshot {
    pub resources: Vec<ResourceView>,
    /// The potentials some node serves.
    pub potentials: Vec<String>,
    /// The nodes with a law manager (where the console starts laws).
    pub managers: Vec<String>,
    /// The running laws' URIs.
    pub laws: Vec<String>,
    /// The nodes with a schema store (`cb/<node>/memory/schemas`).
    pub stores: Vec<String>,
    /// The nodes with a learner (`cb/<node>/manager/learning`).
    pub learners: Vec<String>,
    /// The robots' URIs (`cb/<node>/robot/<robot>`).
    pub robots: Vec<String>,
    /// Why the last lookup failed, if it did.
    pub error: Option<String>,
}

impl Snapshot {
    /// The resources as a set to type-check against, with their declared Jacobians.
    pub fn resource_set(&self) -> ResourceSet {
        let mut set = ResourceSet::new();
        for r in &self.resources {
            if let Ok(name) = ResourceName::new(r.name.clone()) {
                // A name served twice (a sensor and a reference of one name) keeps the first.
                let _ = set.add(Resource::new(name, r.role, r.signal.clone()));
            }
        }
        for r in &self.resources {
            for e in &r.maps {
                if let (Ok(s), Ok(e)) = (ResourceName::new(r.name.clone()), ResourceName::new(e)) {
                    let _ = set.declare_jacobian(&s, &e);
                }
            }
        }
        set
    }

    pub fn potential(&self, name: &str) -> Option<PotentialKind> {
        self.potentials
            .iter()
            .any(|p| p == name)
            .then(|| PotentialKind::ALL.into_iter().find(|k| k.name() == name))
            .flatten()
    }
}

/// The refresher's outputs: the latest snapshot, and the laws' statuses as they come.
#[derive(Clone, Debug)]
pub struct Directory {
    pub snapshot: watch::Receiver<Arc<Snapshot>>,
    /// Events for the pages, by name, as JSON text: `status` (`{"uri", "status", "samples"}`, a
    /// law's), `learning` (`{"uri", "state"}`, a learning run's), `scene` (a robot's) and
    /// `sequence` (a sequence's progress).
    pub statuses: broadcast::Sender<(&'static str, Arc<str>)>,
    /// The latest status of each law followed, for a page that connects later.
    pub latest: Arc<Mutex<BTreeMap<String, Arc<str>>>>,
    followed: Arc<Mutex<HashMap<String, Followed>>>,
}

/// A law whose statuses are passed on.
#[derive(Debug)]
struct Followed {
    task: tokio::task::JoinHandle<()>,
    /// Whether a lookup has listed it yet (a law the console starts is followed before).
    listed: bool,
    since: tokio::time::Instant,
}

/// How long a law followed from its start may go unlisted before it is given up.
const UNLISTED: Duration = Duration::from_secs(10);

impl Directory {
    /// Starts the refresher on the current runtime; it runs until the process ends.
    pub fn start(node: Arc<Node>) -> Self {
        let (tx, snapshot) = watch::channel(Arc::new(Snapshot::default()));
        let (statuses, _) = broadcast::channel(1024);
        let directory = Self {
            snapshot,
            statuses,
            latest: Arc::default(),
            followed: Arc::default(),
        };
        tokio::spawn(scenes(Arc::clone(&node), directory.clone()));
        tokio::spawn(refresh(node, tx, directory.clone()));
        directory
    }

    /// Follows the law at `uri` from now, before it is started (so its first cycles are seen),
    /// and before any lookup lists it.
    pub async fn follow_from_start(&self, node: &Arc<Node>, uri: &Uri) {
        let Ok(subscription) = node.subscribe(uri).await else {
            return;
        };
        let task = tokio::spawn(follow(
            Arc::clone(node),
            uri.clone(),
            subscription,
            self.clone(),
        ));
        let followed = Followed {
            task,
            listed: false,
            since: tokio::time::Instant::now(),
        };
        if let Some(old) = self
            .followed
            .lock()
            .expect("not poisoned")
            .insert(uri.to_string(), followed)
        {
            old.task.abort();
        }
    }

    /// Passes on the states of the learning run at `uri` until it ends (done, stopped or
    /// failed); the subscription is made before this returns, so no state is missed after it.
    /// Abort the task it returns if the run does not start.
    pub async fn follow_run(
        &self,
        node: &Arc<Node>,
        uri: &Uri,
    ) -> Option<tokio::task::AbortHandle> {
        let subscription = node.subscribe(uri).await.ok()?;
        let statuses = self.statuses.clone();
        let key = uri.to_string();
        let task = tokio::spawn(async move {
            while let Some(note) = subscription.next().await {
                let text: Arc<str> = serde_json::json!({"uri": key, "state": note.state})
                    .to_string()
                    .into();
                let _ = statuses.send(("learning", text));
                if matches!(
                    note.state["phase"].as_str(),
                    Some("done" | "stopped" | "failed")
                ) {
                    break;
                }
            }
        });
        Some(task.abort_handle())
    }

    /// Stops following `uri` (its start failed).
    pub fn forget(&self, uri: &Uri) {
        if let Some(f) = self
            .followed
            .lock()
            .expect("not poisoned")
            .remove(&uri.to_string())
        {
            f.task.abort();
        }
    }

    /// Follows the laws listed that are not followed yet; forgets those that went.
    async fn follow_listed(&self, node: &Arc<Node>, laws: &[String]) {
        {
            let mut followed = self.followed.lock().expect("not poisoned");
            followed.retain(|uri, f| {
                let keep = laws.contains(uri) || (!f.listed && f.since.elapsed() < UNLISTED);
                if !keep {
                    f.task.abort();
                    self.latest.lock().expect("not poisoned").remove(uri);
                }
                keep
            });
            for uri in laws {
                if let Some(f) = followed.get_mut(uri) {
                    f.listed = true;
                }
            }
        }
        for uri in laws {
            let new = !self
                .followed
                .lock()
                .expect("not poisoned")
                .contains_key(uri);
            if new && let Ok(parsed) = Uri::parse(uri) {
                self.follow_from_start(node, &parsed).await;
                if let Some(f) = self.followed.lock().expect("not poisoned").get_mut(uri) {
                    f.listed = true;
                }
            }
        }
    }
}

struct Known {
    view: ResourceView,
    missed: u32,
}

async fn refresh(node: Arc<Node>, tx: watch::Sender<Arc<Snapshot>>, directory: Directory) {
    let mut known: HashMap<String, Known> = HashMap::new();
    let mut laws_missed: HashMap<String, u32> = HashMap::new();
    loop {
        let mut next = Snapshot::default();
        match node.lookup(&Filter::default()).await {
            Ok(infos) => {
                let mut seen = Vec::new();
                for info in &infos {
                    let Some(kind) = ServiceKind::of(&info.uri) else {
                        continue;
                    };
                    let key = info.uri.to_string();
                    match kind {
                        ServiceKind::Potential => next.potentials.push(info.uri.name.to_string()),
                        ServiceKind::Manager if info.uri.name.as_str() == "laws" => {
                            next.managers.push(info.uri.node.to_string())
                        }
                        ServiceKind::Manager if info.uri.name.as_str() == "learning" => {
                            next.learners.push(info.uri.node.to_string())
                        }
                        ServiceKind::Memory if info.uri.name.as_str() == "schemas" => {
                            next.stores.push(info.uri.node.to_string())
                        }
                        ServiceKind::Robot => next.robots.push(key.clone()),
                        ServiceKind::Law => {
                            next.laws.push(key.clone());
                            laws_missed.insert(key.clone(), 0);
                        }
                        _ => {}
                    }
                    let Some(role) = kind.role() else { continue };
                    seen.push(key.clone());
                    if let Some(k) = known.get_mut(&key) {
                        k.missed = 0;
                    } else if let Some(view) = read(&node, &info.uri, role).await {
                        known.insert(key, Known { view, missed: 0 });
                    }
                }
                for (key, k) in &mut known {
                    if !seen.contains(key) {
                        k.missed += 1;
                    }
                }
                known.retain(|_, k| k.missed < 2);
                // A law missing from one lookup is kept (and followed) until it misses two.
                for (uri, missed) in &mut laws_missed {
                    if !next.laws.contains(uri) {
                        *missed += 1;
                        if *missed < 2 {
                            next.laws.push(uri.clone());
                        }
                    }
                }
                laws_missed.retain(|_, m| *m < 2);
            }
            Err(e) => {
                next.error = Some(format!("cannot look the network up: {e}"));
                next.laws = tx.borrow().laws.clone();
                next.managers = tx.borrow().managers.clone();
                next.potentials = tx.borrow().potentials.clone();
                next.stores = tx.borrow().stores.clone();
                next.learners = tx.borrow().learners.clone();
                next.robots = tx.borrow().robots.clone();
            }
        }
        next.resources = known.values().map(|k| k.view.clone()).collect();
        next.resources.sort_by(|a, b| a.name.cmp(&b.name));
        next.potentials.sort();
        next.potentials.dedup();
        next.managers.sort();
        next.managers.dedup();
        next.laws.sort();
        next.laws.dedup();
        for nodes in [&mut next.stores, &mut next.learners, &mut next.robots] {
            nodes.sort();
            nodes.dedup();
        }
        directory.follow_listed(&node, &next.laws).await;
        tx.send_if_modified(|current| {
            if **current == next {
                false
            } else {
                *current = Arc::new(next);
                true
            }
        });
        tokio::time::sleep(REFRESH).await;
    }
}

/// While a page listens, reads each robot's scene (`docs/PROTOCOL.md`, the robot service) every
/// [`SCENE_PERIOD`] and passes it on as a `scene` event `{"uri", "time", "scene"}`.
async fn scenes(node: Arc<Node>, directory: Directory) {
    let mut ticks = tokio::time::interval(SCENE_PERIOD);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        ticks.tick().await;
        if directory.statuses.receiver_count() == 0 {
            continue;
        }
        let robots = directory.snapshot.borrow().robots.clone();
        for uri in robots {
            let Ok(parsed) = Uri::parse(&uri) else {
                continue;
            };
            let Ok(info) = node.call(&parsed, Operation::Get).await else {
                continue;
            };
            let Ok(info) = serde_json::from_value::<cb_actors::contract::RobotInfo>(info) else {
                continue;
            };
            if let Some(scene) = info.scene {
                let text: Arc<str> =
                    serde_json::json!({"uri": uri, "time": info.time, "scene": scene})
                        .to_string()
                        .into();
                let _ = directory.statuses.send(("scene", text));
            }
        }
    }
}

/// A resource's view, read with one `get`; `None` if it does not answer as its kind should.
async fn read(node: &Node, uri: &Uri, role: Role) -> Option<ResourceView> {
    let value = node.call(uri, Operation::Get).await.ok()?;
    let address = Address::of(uri).ok()?;
    let (signal, maps) = match role {
        Role::Effector => (
            serde_json::from_value::<EffectorStatus>(value).ok()?.ty,
            Vec::new(),
        ),
        _ => {
            let s = serde_json::from_value::<SensorState>(value).ok()?;
            let maps = s
                .maps
                .iter()
                .filter_map(|e| address.sibling(e).ok())
                .map(|a| a.name().to_string())
                .collect();
            (s.ty, maps)
        }
    };
    Some(ResourceView {
        name: address.name().to_string(),
        role,
        ty: signal.to_string(),
        maps,
        signal,
    })
}

/// Follows one law's statuses until its task is aborted (the law went). Between two statuses
/// passed on, the potentials are sampled every [`SAMPLE`] seconds of robot time and sent with
/// the next one, so a plot is smooth however few statuses the page gets.
async fn follow(node: Arc<Node>, uri: Uri, subscription: Subscription, directory: Directory) {
    let key = uri.to_string();
    let publish = |status: &serde_json::Value, samples: Vec<serde_json::Value>| {
        let text: Arc<str> = serde_json::json!({"uri": key, "status": status, "samples": samples})
            .to_string()
            .into();
        directory
            .latest
            .lock()
            .expect("not poisoned")
            .insert(key.clone(), Arc::clone(&text));
        // No page listening is not an error.
        let _ = directory.statuses.send(("status", text));
    };
    // The status now (a quiescent law may not cycle again for a while).
    if let Ok(status) = node.call(&uri, Operation::Get).await {
        publish(&status, Vec::new());
    }
    let period = Duration::from_secs(1) / STATUS_RATE;
    let mut last_sent = tokio::time::Instant::now() - period;
    let mut last_shape: Option<(serde_json::Value, serde_json::Value)> = None;
    let mut samples = Vec::new();
    let mut sampled = f64::NEG_INFINITY;
    while let Some(note) = subscription.next().await {
        let status = &note.state;
        if let Some(t) = status["time"].as_f64() {
            if t < sampled {
                // The robot's clock went back (it restarted).
                samples.clear();
                sampled = f64::NEG_INFINITY;
            }
            if t - sampled >= SAMPLE && samples.len() < MAX_SAMPLES {
                let phis: Vec<serde_json::Value> = status["controllers"]
                    .as_array()
                    .map(|cs| cs.iter().map(|c| c["phi"].clone()).collect())
                    .unwrap_or_default();
                samples.push(serde_json::json!([t, phis]));
                sampled = t;
            }
        }
        let shape = (status["phase"].clone(), status["state"].clone());
        let changed = last_shape.as_ref() != Some(&shape);
        if changed || last_sent.elapsed() >= period {
            publish(status, std::mem::take(&mut samples));
            last_sent = tokio::time::Instant::now();
            last_shape = Some(shape);
        }
    }
}
