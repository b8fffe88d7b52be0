//! Binding a law's resources by URI: each one found on its node (as the kind its role allows),
//! its type read, its Jacobian mappings declared, and the robots whose frames carry it
//! subscribed to.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use cb_runtime::node::{Node, NodeError};
use cb_runtime::wire::{Operation, Uri};
use cb_services::world::Occupancy;
use cb_services::{
    Chain, ControlLaw, Resource, ResourceName, ResourceSet, RobotModel, Role, SignalType,
};

use super::read::{Read, decode};
use super::runner::Feed;
use super::{BindError, Bound, Source};
use crate::contract::{Address, RobotInfo, RobotKinematics, RobotPlanning, ServiceKind};
use crate::robot::RobotFrame;

/// The chains the effectors of the law's robots drive, by the effectors' names.
pub(super) type Chains = BTreeMap<ResourceName, Arc<Chain>>;
/// The occupancy of the law's robots' worlds over their position sensors' spaces, by sensor.
pub(super) type Grids = BTreeMap<ResourceName, Arc<Occupancy>>;

/// What the robots' services say of their bodies and worlds, for the potentials that need more
/// than signals: the chains (manipulability) and the planning grids (harmonic, with a goal).
#[derive(Debug, Default)]
pub(super) struct Models {
    pub chains: Chains,
    pub grids: Grids,
}

/// Finds each resource of `law`, reads its type, and builds the resource set it binds against;
/// a resource whose robot streams frames is read from them (its feed added to `feeds`, or one
/// already there reused), any other by requests. Also the chains of the robots' effectors and
/// their planning grids, as their robot services give them.
pub(super) async fn resolve(
    node: &Arc<Node>,
    law: &ControlLaw,
    timeout: Duration,
    feeds: &mut Vec<Feed>,
) -> Result<(ResourceSet, Vec<Bound>, Models), BindError> {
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
            Read::Lost | Read::Framed(_) => return Err(bad("no state".into())),
        };
        set.add(Resource::new(name.clone(), role, ty))
            .map_err(|e| bad(e.to_string()))?;
        let source = if k == ServiceKind::Reference {
            Source::Watch
        } else {
            Source::Poll
        };
        bound.push(Bound {
            address,
            uri,
            role,
            source,
        });
    }
    let mut nodes: Vec<&str> = bound.iter().map(|b| b.address.node().as_str()).collect();
    nodes.sort_unstable();
    nodes.dedup();
    let mut carried: BTreeMap<(String, String), usize> = BTreeMap::new();
    let mut models = Models::default();
    for on in nodes {
        for (local, robot) in robots_on(node, on, feeds, &mut models).await {
            carried.entry((on.to_string(), local)).or_insert(robot);
        }
    }
    for b in &mut bound {
        let key = (b.address.node().to_string(), b.address.local().to_string());
        if let Some(&robot) = carried.get(&key) {
            let local = ResourceName::new(b.address.local().as_str())
                .expect("a local name is a resource name");
            b.source = Source::Frame { robot, local };
        }
    }
    for (sensor, effector) in maps {
        if set.get(&effector).is_some() {
            set.declare_jacobian(&sensor, &effector)
                .expect("both resources are in the set");
        }
    }
    Ok((set, bound, models))
}

/// The robots on node `on` that stream frames: each subscribed (or its feed in `feeds` reused),
/// with the local names of the resources its frames carry and the feed's index.
async fn robots_on(
    node: &Node,
    on: &str,
    feeds: &mut Vec<Feed>,
    models: &mut Models,
) -> Vec<(String, usize)> {
    let filter = cb_runtime::node::Filter {
        kind: Some(ServiceKind::Robot.to_string()),
        ..Default::default()
    };
    let robots = match node.lookup(&filter).await {
        Ok(infos) => infos,
        Err(e) => {
            tracing::debug!("no robots found on {on}; its resources are requested: {e}");
            return Vec::new();
        }
    };
    let mut carried = Vec::new();
    for robot in robots.into_iter().filter(|i| i.uri.node.as_str() == on) {
        let info = match robot_info(node, &robot.uri).await {
            Ok(info) => info,
            Err(e) => {
                tracing::debug!(uri = %robot.uri, "{e}; its resources are requested");
                continue;
            }
        };
        if let Some(k) = &info.kinematics {
            chains_of(on, k, &mut models.chains);
        }
        grids_of(on, &info.planning, &mut models.grids);
        let index = match feeds.iter().position(|f| f.uri == robot.uri) {
            Some(i) => {
                feeds[i].planning_revision = info.planning_revision;
                i
            }
            None => match node.subscribe_frames::<RobotFrame>(&robot.uri).await {
                Ok(stream) => {
                    feeds.push(Feed {
                        uri: robot.uri.clone(),
                        stream,
                        used: None,
                        planning_revision: info.planning_revision,
                    });
                    feeds.len() - 1
                }
                Err(e) => {
                    tracing::debug!(uri = %robot.uri, "cannot subscribe to its frames: {e}");
                    continue;
                }
            },
        };
        for name in info
            .sensors
            .into_iter()
            .chain(info.references)
            .chain(info.effectors)
        {
            carried.push((name, index));
        }
    }
    carried
}

/// What the robot service at `uri` says of itself, or why it says nothing useful.
pub(super) async fn robot_info(node: &Node, uri: &Uri) -> Result<RobotInfo, String> {
    let value = node
        .call(uri, Operation::Get)
        .await
        .map_err(|e| format!("the robot does not answer: {e}"))?;
    serde_json::from_value(value).map_err(|e| format!("not a robot's state: {e}"))
}

/// The chains `kinematics` describes, added to `chains` under node `on`'s names; one that does
/// not build is left out (a controller that needs it then says the plant has no chain).
fn chains_of(on: &str, kinematics: &RobotKinematics, chains: &mut Chains) {
    let model = match URDFS.get(&kinematics.urdf) {
        Ok(m) => m,
        Err(e) => {
            tracing::debug!(node = on, "the robot's URDF does not read: {e}");
            return;
        }
    };
    for (effector, links) in &kinematics.chains {
        let (Ok(address), Ok(chain)) = (
            Address::new(on, effector),
            model.chain_between(&links.base, &links.tip),
        ) else {
            tracing::debug!(node = on, effector, "its chain does not build");
            continue;
        };
        chains.insert(address.name().clone(), Arc::new(chain));
    }
}

/// How many parsed URDFs [`Urdfs`] keeps.
const URDFS_KEPT: usize = 4;

/// The robot models the last few URDFs describe, each parsed once (keyed by the text), the
/// most recently used last.
struct Urdfs(Mutex<Vec<(String, Arc<RobotModel>)>>);

/// The process's parsed URDFs: a law binds again for every action of an episode, and reading
/// the robot's URDF was most of a bind's work.
static URDFS: Urdfs = Urdfs::new();

impl Urdfs {
    const fn new() -> Self {
        Self(Mutex::new(Vec::new()))
    }

    /// The model `urdf` describes. A URDF that does not read is not kept.
    fn get(&self, urdf: &str) -> Result<Arc<RobotModel>, cb_services::kinematics::KinematicsError> {
        let kept = || self.0.lock().unwrap_or_else(PoisonError::into_inner);
        {
            let mut kept = kept();
            if let Some(i) = kept.iter().position(|(text, _)| text == urdf) {
                let hit = kept.remove(i);
                let model = Arc::clone(&hit.1);
                kept.push(hit);
                return Ok(model);
            }
        }
        let model = Arc::new(RobotModel::from_urdf_str(urdf)?);
        let mut kept = kept();
        kept.push((urdf.to_string(), Arc::clone(&model)));
        if kept.len() > URDFS_KEPT {
            kept.remove(0);
        }
        Ok(model)
    }
}

/// `grids` with node `on`'s replaced by those `planning` gives (a robot's grids fetched
/// again).
pub(super) fn regrid(grids: &Grids, on: &str, planning: &[RobotPlanning]) -> Grids {
    let mut kept: Grids = grids
        .iter()
        .filter(|(name, _)| Address::parse(name).is_ok_and(|a| a.node().as_str() != on))
        .map(|(name, g)| (name.clone(), Arc::clone(g)))
        .collect();
    grids_of(on, planning, &mut kept);
    kept
}

/// The planning grids a robot on node `on` gives, added to `grids` under its sensors' names
/// there; one that does not decode is left out (a harmonic controller with a goal on those
/// sensors then reads absent).
fn grids_of(on: &str, planning: &[RobotPlanning], grids: &mut Grids) {
    for p in planning {
        let occupancy = match p.occupancy() {
            Ok(o) => Arc::new(o),
            Err(e) => {
                tracing::debug!(node = on, "a planning grid does not decode: {e}");
                continue;
            }
        };
        for sensor in &p.sensors {
            if let Ok(address) = Address::new(on, sensor) {
                grids.insert(address.name().clone(), Arc::clone(&occupancy));
            }
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_urdf_is_read_once_while_it_is_among_the_last_few_and_a_bad_one_is_not_kept() {
        let (panda, elbow) = (
            include_str!("../../../models/panda.urdf"),
            include_str!("../../../models/elbow.urdf"),
        );
        let models = Urdfs::new();
        let first = models.get(panda).unwrap();
        assert!(Arc::ptr_eq(&first, &models.get(panda).unwrap()));
        assert!(models.get("<robot name=").is_err());
        assert!(
            models.get("<robot name=").is_err(),
            "still refused, not kept"
        );
        let other = models.get(elbow).unwrap();
        assert!(!Arc::ptr_eq(&first, &other));
        assert!(Arc::ptr_eq(&first, &models.get(panda).unwrap()));
        assert_eq!(models.0.lock().unwrap().len(), 2);
    }
}
