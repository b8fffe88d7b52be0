//! Robot description files: TOML beside a URDF, saying what the simulator serves of the robot
//! (the format, with an example: `docs/ROBOT_DESCRIPTION.md`).
//!
//! Everything is checked when the file is read, against the URDF, with an error that names the
//! entry and says what is wrong and what would fit: unknown fields, links the URDF does not
//! have, a tip that is not below its base, an effector with no moving joint, a joint claimed by
//! two effectors, a home pose of the wrong length, names that are not resource names or are
//! used twice, a stereo pair or placement that names nothing, scene bodies that do not build,
//! an effector's solid link bodies naming links the URDF lacks or not moved by it, or of a
//! radius out of range.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use cb_actors::contract::Address;
use cb_services::kinematics::KinematicsError;
use cb_services::math::{Isometry3, Translation3, UnitQuaternion, Vector3};
use cb_services::world::BodyKind;
use cb_services::{ResourceName, RobotModel};
use serde::Deserialize;

use super::bodies::{BodySpec, world_of};
use super::{EffectorSpec, Inner, LinkBody, Model, Placement, Planning, SensorSpec};

/// The most fingertips a hand may have.
pub const MAX_TIPS: usize = 5;

/// Why a robot description was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DescriptionError {
    #[error("cannot read {}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("not a robot description: {0}")]
    Toml(String),
    #[error("the description names no URDF: give `urdf = \"FILE\"` in it, or --urdf")]
    NoUrdf,
    #[error("the URDF: {0}")]
    Urdf(#[source] KinematicsError),
    #[error("{0}")]
    Invalid(String),
}

fn invalid(reason: impl Into<String>) -> DescriptionError {
    DescriptionError::Invalid(reason.into())
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: String,
    #[serde(default)]
    urdf: Option<PathBuf>,
    #[serde(default)]
    mount: Pose,
    effectors: Vec<EffectorFile>,
    #[serde(default)]
    positions: Vec<PositionFile>,
    #[serde(default)]
    cameras: Vec<CameraFile>,
    #[serde(default)]
    stereo: Option<StereoFile>,
    #[serde(default)]
    bodies: Vec<BodySpec>,
    #[serde(default)]
    placement: Option<PlacementFile>,
    #[serde(default)]
    planning: Vec<PlanningFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanningFile {
    #[serde(default)]
    sensors: Option<Vec<String>>,
    #[serde(default = "default_cell")]
    cell: f64,
    #[serde(default = "default_margin")]
    margin: f64,
    #[serde(default)]
    min: Option<[f64; 3]>,
    #[serde(default)]
    max: Option<[f64; 3]>,
    #[serde(default)]
    slab: Option<[f64; 2]>,
    #[serde(default)]
    goal_within: Option<f64>,
}

fn default_cell() -> f64 {
    Planning::CELL
}

fn default_margin() -> f64 {
    Planning::MARGIN
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Pose {
    #[serde(default)]
    position: [f64; 3],
    #[serde(default)]
    rpy: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EffectorFile {
    name: String,
    base: String,
    #[serde(default)]
    tip: Option<String>,
    #[serde(default)]
    tips: Option<Vec<String>>,
    #[serde(default = "default_gain")]
    gain: f64,
    #[serde(default = "default_max_velocity")]
    max_velocity: f64,
    #[serde(default)]
    home: Option<Vec<f64>>,
    #[serde(default)]
    space: Option<String>,
    #[serde(default)]
    bodies: Vec<LinkBodyFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LinkBodyFile {
    from: String,
    to: String,
    radius: f64,
}

/// The most solid parts one effector may have.
pub const MAX_LINK_BODIES: usize = 16;
/// The largest radius of a link's solid part, m.
pub const MAX_LINK_RADIUS: f64 = 0.5;

fn default_gain() -> f64 {
    20.0
}

fn default_max_velocity() -> f64 {
    1.5
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PositionFile {
    name: String,
    link: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    name: String,
    link: String,
    #[serde(default)]
    depth: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StereoFile {
    left: String,
    right: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlacementFile {
    look: Region,
    #[serde(default)]
    reach: Option<Region>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Region {
    x: [f64; 2],
    y: [f64; 2],
    z: f64,
}

/// Reads `path` and the URDF it names (relative to its directory), or `urdf` when given.
pub fn load(path: &Path, urdf: Option<&Path>) -> Result<Model, DescriptionError> {
    let read = |path: &Path| {
        std::fs::read_to_string(path).map_err(|source| DescriptionError::Read {
            path: path.to_path_buf(),
            source,
        })
    };
    let text = read(path)?;
    let file = from_toml(&text)?;
    let urdf_path = match (urdf, &file.urdf) {
        (Some(given), _) => given.to_path_buf(),
        (None, Some(named)) => path.parent().unwrap_or(Path::new(".")).join(named),
        (None, None) => return Err(DescriptionError::NoUrdf),
    };
    let urdf = read(&urdf_path)?;
    build(file, &urdf)
}

/// A description and its URDF, both as text.
pub fn parse(text: &str, urdf: &str) -> Result<Model, DescriptionError> {
    build(from_toml(text)?, urdf)
}

fn from_toml(text: &str) -> Result<File, DescriptionError> {
    toml::from_str(text).map_err(|e| DescriptionError::Toml(e.to_string().trim_end().to_string()))
}

fn resource_name(what: &str, name: &str) -> Result<ResourceName, DescriptionError> {
    let n = ResourceName::new(name).map_err(|e| invalid(format!("{what}: {e}")))?;
    if name.contains('/') {
        return Err(invalid(format!(
            "{what}: `{name}` has a `/`; a robot's resources are named within its node"
        )));
    }
    Ok(n)
}

fn finite(what: &str, values: &[f64]) -> Result<(), DescriptionError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(invalid(format!("{what}: {v} is not a finite number"))),
        None => Ok(()),
    }
}

fn link_of<'a>(model: &RobotModel, what: &str, link: &'a str) -> Result<&'a str, DescriptionError> {
    if model.links().iter().any(|l| l == link) {
        Ok(link)
    } else {
        Err(invalid(format!(
            "{what}: the URDF has no link `{link}`; its links: {}",
            model.links().join(", ")
        )))
    }
}

/// The moving joints from `base` to `tip`, in chain order.
fn joints_between(
    model: &RobotModel,
    what: &str,
    base: &str,
    tip: &str,
) -> Result<Vec<String>, DescriptionError> {
    link_of(model, what, base)?;
    link_of(model, what, tip)?;
    let chain = model.chain_between(base, tip).map_err(|e| match e {
        KinematicsError::NotAncestor { .. } => invalid(format!(
            "{what}: link `{tip}` is not below link `{base}` in the URDF"
        )),
        e => invalid(format!("{what}: {e}")),
    })?;
    Ok(chain.joints().iter().map(|j| j.name.clone()).collect())
}

/// An effector's solid parts, checked: each end a URDF link, at least one end moved by one of
/// `joints` (the effector's), a positive radius of at most [`MAX_LINK_RADIUS`].
fn link_bodies(
    model: &RobotModel,
    what: &str,
    bodies: &[LinkBodyFile],
    joints: &[String],
) -> Result<Vec<LinkBody>, DescriptionError> {
    if bodies.len() > MAX_LINK_BODIES {
        return Err(invalid(format!(
            "{what}: at most {MAX_LINK_BODIES} bodies, got {}",
            bodies.len()
        )));
    }
    bodies
        .iter()
        .map(|b| {
            let what = format!("{what}: body `{}`..`{}`", b.from, b.to);
            link_of(model, &what, &b.from)?;
            link_of(model, &what, &b.to)?;
            if b.from == b.to {
                return Err(invalid(format!("{what}: its two ends are one link")));
            }
            if !(b.radius > 0.0 && b.radius <= MAX_LINK_RADIUS) {
                return Err(invalid(format!(
                    "{what}: radius must be above 0 and at most {MAX_LINK_RADIUS} m, got {}",
                    b.radius
                )));
            }
            let moved = [&b.from, &b.to].into_iter().any(|end| {
                model
                    .chain(end)
                    .is_ok_and(|c| c.joints().iter().any(|j| joints.contains(&j.name)))
            });
            if !moved {
                return Err(invalid(format!(
                    "{what}: neither end is moved by the effector's joints ({})",
                    joints.join(", ")
                )));
            }
            Ok(LinkBody {
                from: b.from.clone(),
                to: b.to.clone(),
                radius: b.radius,
            })
        })
        .collect()
}

fn build(file: File, urdf: &str) -> Result<Model, DescriptionError> {
    let model = RobotModel::from_urdf_str(urdf).map_err(DescriptionError::Urdf)?;
    Address::new(&file.name, "x").map_err(|_| {
        invalid(format!(
            "name: `{}` cannot name a node (ASCII letters, digits, `_` and `-`)",
            file.name
        ))
    })?;
    finite("mount", &file.mount.position)?;
    finite("mount", &file.mount.rpy)?;
    let [r, p, y] = file.mount.rpy;
    let mount = Isometry3::from_parts(
        Translation3::from(Vector3::from(file.mount.position)),
        UnitQuaternion::from_euler_angles(r, p, y),
    );
    if file.effectors.is_empty() {
        return Err(invalid(
            "effectors: none given; a robot needs at least one chain to command",
        ));
    }
    let mut names: BTreeSet<String> = BTreeSet::new();
    let mut claim = |what: &str, name: String| -> Result<(), DescriptionError> {
        resource_name(what, &name)?;
        if names.insert(name.clone()) {
            Ok(())
        } else {
            Err(invalid(format!("{what}: the name `{name}` is used twice")))
        }
    };
    let mut effectors = Vec::new();
    let mut hands = Vec::new();
    let mut collisions = Vec::new();
    let mut claimed: BTreeSet<String> = BTreeSet::new();
    for e in file.effectors {
        let what = format!("effector `{}`", e.name);
        claim(&what, e.name.clone())?;
        claim(&what, format!("{}.joints", e.name))?;
        let chain = e.tip.as_ref().map(|tip| (e.base.clone(), tip.clone()));
        let joints = match (&e.tip, &e.tips) {
            (Some(tip), None) => joints_between(&model, &what, &e.base, tip)?,
            (None, Some(tips)) => {
                if tips.is_empty() || tips.len() > MAX_TIPS {
                    return Err(invalid(format!(
                        "{what}: a hand has 1 to {MAX_TIPS} fingertips, got {}",
                        tips.len()
                    )));
                }
                let mut joints = Vec::new();
                for tip in tips {
                    joints.extend(joints_between(&model, &what, &e.base, tip)?);
                }
                claim(&what, format!("{}.contact", e.name))?;
                hands.push(SensorSpec::Contact {
                    hand: e.name.clone(),
                    tips: tips.clone(),
                });
                joints
            }
            _ => {
                return Err(invalid(format!(
                    "{what}: give `tip` (a chain from `base` to it) or `tips` (a hand's \
                     fingertips), not both or neither"
                )));
            }
        };
        if joints.is_empty() {
            return Err(invalid(format!(
                "{what}: no joint moves between `{}` and {}",
                e.base,
                e.tip
                    .as_ref()
                    .map(|t| format!("`{t}`"))
                    .unwrap_or_else(|| "its fingertips".into())
            )));
        }
        for j in &joints {
            if !claimed.insert(j.clone()) {
                return Err(invalid(format!(
                    "{what}: joint `{j}` is already moved by another effector (or twice by this one)"
                )));
            }
        }
        if !(e.gain > 0.0 && e.gain.is_finite()) {
            return Err(invalid(format!(
                "{what}: gain must be above zero (1/s), got {}",
                e.gain
            )));
        }
        if !(e.max_velocity > 0.0 && e.max_velocity.is_finite()) {
            return Err(invalid(format!(
                "{what}: max_velocity must be above zero, got {}",
                e.max_velocity
            )));
        }
        let home = e.home.unwrap_or_else(|| vec![0.0; joints.len()]);
        if home.len() != joints.len() {
            return Err(invalid(format!(
                "{what}: home has {} values for its {} joints ({})",
                home.len(),
                joints.len(),
                joints.join(", ")
            )));
        }
        finite(&what, &home)?;
        if let Some(space) = &e.space {
            resource_name(&format!("{what}: space"), space)?;
        }
        let bodies = link_bodies(&model, &what, &e.bodies, &joints)?;
        if !bodies.is_empty() {
            claim(&what, format!("{}.collision", e.name))?;
            collisions.push(SensorSpec::Collision {
                effector: e.name.clone(),
            });
        }
        effectors.push(EffectorSpec {
            name: e.name,
            joints,
            gain: e.gain,
            max_velocity: e.max_velocity,
            home,
            space: e.space,
            chain,
            bodies,
        });
    }
    let mut sensors: Vec<SensorSpec> = effectors
        .iter()
        .map(|e| SensorSpec::Joints {
            effector: e.name.clone(),
        })
        .collect();
    for p in file.positions {
        let what = format!("position `{}`", p.name);
        claim(&what, p.name.clone())?;
        link_of(&model, &what, &p.link)?;
        sensors.push(SensorSpec::Position {
            name: p.name,
            link: p.link,
        });
    }
    sensors.extend(hands);
    sensors.extend(collisions);
    let mut depth = Vec::new();
    for c in &file.cameras {
        let what = format!("camera `{}`", c.name);
        claim(&what, c.name.clone())?;
        for (hue, _) in crate::sim::HUES {
            claim(&what, format!("{}.{hue}", c.name))?;
            if c.depth {
                claim(&what, format!("depth.{hue}"))?;
            }
        }
        link_of(&model, &what, &c.link)?;
        sensors.push(SensorSpec::Camera {
            name: c.name.clone(),
            link: c.link.clone(),
        });
        if c.depth {
            depth.push(SensorSpec::Depth {
                camera: c.name.clone(),
            });
        }
    }
    if depth.len() > 1 {
        return Err(invalid(
            "cameras: only one camera may have depth (its points are served as `depth.<hue>`)",
        ));
    }
    if let Some(s) = file.stereo {
        for side in [&s.left, &s.right] {
            if !file.cameras.iter().any(|c| &c.name == side) {
                return Err(invalid(format!(
                    "stereo: no camera `{side}`; the cameras: {}",
                    file.cameras
                        .iter()
                        .map(|c| c.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
        }
        if s.left == s.right {
            return Err(invalid("stereo: the left and right cameras are one camera"));
        }
        for (hue, _) in crate::sim::HUES {
            claim("stereo", format!("stereo.{hue}"))?;
        }
        sensors.push(SensorSpec::Stereo {
            left: s.left,
            right: s.right,
        });
    }
    sensors.extend(depth);
    let world = world_of(&file.bodies).map_err(|e| invalid(format!("bodies: {e}")))?;
    let region = |what: &str, r: Option<Region>| -> Result<Option<Placement>, DescriptionError> {
        let Some(r) = r else { return Ok(None) };
        finite(what, &[r.x[0], r.x[1], r.y[0], r.y[1], r.z])?;
        if r.x[0] >= r.x[1] || r.y[0] >= r.y[1] {
            return Err(invalid(format!(
                "{what}: each range is [low, high] with low below high, got x {:?}, y {:?}",
                r.x, r.y
            )));
        }
        Ok(Some(Placement {
            x: (r.x[0], r.x[1]),
            y: (r.y[0], r.y[1]),
            z: r.z,
        }))
    };
    let (look, reach) = match file.placement {
        Some(p) => {
            if world
                .get("red_ball")
                .is_none_or(|b| b.kind() != BodyKind::Object)
            {
                return Err(invalid(
                    "placement: episodes place the object `red_ball`, which the bodies do not have",
                ));
            }
            (
                region("placement.look", Some(p.look))?,
                region("placement.reach", p.reach)?,
            )
        }
        None => (None, None),
    };
    let positions: Vec<&str> = sensors
        .iter()
        .filter_map(|s| match s {
            SensorSpec::Position { name, .. } => Some(name.as_str()),
            _ => None,
        })
        .collect();
    let planning = if file.planning.is_empty() {
        vec![Planning::default()]
    } else {
        let grids = file
            .planning
            .into_iter()
            .enumerate()
            .map(|(i, p)| planning(i, p, &positions))
            .collect::<Result<Vec<_>, _>>()?;
        let mut named: Vec<&str> = Vec::new();
        for g in &grids {
            for s in g.sensors.iter().flatten() {
                if named.contains(&s.as_str()) {
                    return Err(invalid(format!(
                        "planning: `{s}` is in two grids; a sensor plans on one"
                    )));
                }
                named.push(s);
            }
        }
        if grids.iter().filter(|g| g.sensors.is_none()).count() > 1 {
            return Err(invalid(
                "planning: two grids name no sensors; give each but one its `sensors`",
            ));
        }
        grids
    };
    Ok(Model {
        inner: Arc::new(Inner {
            name: file.name,
            urdf: model,
            urdf_text: urdf.into(),
            mount,
            effectors,
            sensors,
            world,
            look,
            reach,
            planning,
        }),
    })
}

/// The `i`-th `[[planning]]` grid checked: sensors that are position sensors, a cell above
/// zero, a margin at least zero, a slab bottom to top, and a box given whole (`min` and `max`),
/// low below high, of at most [`Planning::MAX_CELLS`] cells.
fn planning(i: usize, p: PlanningFile, positions: &[&str]) -> Result<Planning, DescriptionError> {
    let what = format!("planning[{i}]");
    finite(&what, &[p.cell, p.margin])?;
    if p.cell <= 0.0 {
        return Err(invalid(format!(
            "{what}: the cell size must be above zero, got {}",
            p.cell
        )));
    }
    if p.margin < 0.0 {
        return Err(invalid(format!(
            "{what}: the margin must be at least zero, got {}",
            p.margin
        )));
    }
    for s in p.sensors.iter().flatten() {
        if !positions.contains(&s.as_str()) {
            return Err(invalid(format!(
                "{what}: `{s}` is not a position sensor; the position sensors: {}",
                positions.join(", ")
            )));
        }
    }
    if let Some(g) = p.goal_within {
        finite(&what, &[g])?;
        if g < 0.0 {
            return Err(invalid(format!(
                "{what}: goal_within must be at least zero, got {g}"
            )));
        }
    }
    if let Some(slab) = p.slab {
        finite(&what, &slab)?;
        if slab[0] > slab[1] {
            return Err(invalid(format!(
                "{what}: the slab is [bottom, top], got {slab:?}"
            )));
        }
    }
    let bounds = match (p.min, p.max) {
        (None, None) => None,
        (Some(min), Some(max)) => {
            finite(&what, &min)?;
            finite(&what, &max)?;
            let axes = if p.slab.is_some() { 2 } else { 3 };
            if (0..axes).any(|a| min[a] >= max[a]) {
                return Err(invalid(format!(
                    "{what}: the box is [min, max] with min below max on each axis, got min \
                     {min:?}, max {max:?}"
                )));
            }
            let cells: f64 = (0..axes)
                .map(|a| ((max[a] - min[a]) / p.cell).ceil())
                .product();
            if cells > Planning::MAX_CELLS as f64 {
                return Err(invalid(format!(
                    "{what}: the box holds {cells} cells of {} m, more than {}",
                    p.cell,
                    Planning::MAX_CELLS
                )));
            }
            Some([min, max])
        }
        _ => {
            return Err(invalid(format!(
                "{what}: give both `min` and `max` of the box, or neither"
            )));
        }
    };
    Ok(Planning {
        sensors: p.sensors,
        cell: p.cell,
        margin: p.margin,
        bounds,
        slab: p.slab,
        goal_within: p.goal_within,
    })
}
