//! Robot models read from URDF (through `urdf-rs`): the link tree, from which chains are cut.

use std::collections::HashMap;

use super::{Chain, Frame, JointInfo, JointKind, JointRange, KinematicsError, Mimic, PathJoint};
use crate::math::Vector3;

/// The kinematic tree of a robot.
///
/// **Invariant**: link and joint names are unique, every joint connects two known links, every
/// link but the root has exactly one parent joint, and there is exactly one root (so the tree has
/// no cycle); every moving joint that mimics another is in `mimics`, driven by a moving joint
/// that mimics none.
#[derive(Clone, Debug)]
pub struct RobotModel {
    name: String,
    root: String,
    links: Vec<String>,
    /// For each link but the root, the joint whose child it is.
    parent: HashMap<String, urdf_rs::Joint>,
    /// For each moving joint with a `<mimic>`, what drives it (mimics of mimics followed to the
    /// end).
    mimics: HashMap<String, Mimic>,
}

impl RobotModel {
    /// Reads a URDF document.
    ///
    /// Only the kinematics is read: each link's name and every joint. What kinematics does not
    /// need — visuals, collisions, inertials, materials and their textures, meshes (`package://`
    /// or not), transmissions, Gazebo and `ros2_control` tags, a limit's effort and velocity (which
    /// may be left out) — is left out before the document
    /// is parsed, so descriptions as they come from robot packages load. A joint that breaks
    /// kinematics (no name, an unknown type, a missing parent or child, an origin, axis or limit
    /// that is not numbers) is refused by name.
    pub fn from_urdf_str(xml: &str) -> Result<Self, KinematicsError> {
        let kinematic = kinematic_part(xml)?;
        let robot = urdf_rs::read_from_string(&kinematic)
            .map_err(|e| KinematicsError::Urdf(e.to_string()))?;
        Self::from_urdf(robot)
    }

    fn from_urdf(robot: urdf_rs::Robot) -> Result<Self, KinematicsError> {
        let invalid = |msg: String| Err(KinematicsError::Urdf(msg));
        let mut links: Vec<String> = Vec::with_capacity(robot.links.len());
        for link in &robot.links {
            if links.contains(&link.name) {
                return invalid(format!("link `{}` is defined twice", link.name));
            }
            links.push(link.name.clone());
        }
        let mut parent = HashMap::new();
        for joint in robot.joints {
            for end in [&joint.parent.link, &joint.child.link] {
                if !links.contains(end) {
                    return invalid(format!("joint `{}` names unknown link `{end}`", joint.name));
                }
            }
            let child = joint.child.link.clone();
            if let Some(other) = parent.insert(child.clone(), joint) {
                return invalid(format!(
                    "link `{child}` is the child of two joints (`{}` and another)",
                    other.name
                ));
            }
        }
        if links.is_empty() {
            return invalid("the robot has no links".into());
        }
        let roots: Vec<&String> = links.iter().filter(|l| !parent.contains_key(*l)).collect();
        let root = match roots.as_slice() {
            [root] => (*root).clone(),
            [] => return invalid("the links form a cycle: no link is the root".into()),
            many => {
                let names: Vec<&str> = many.iter().map(|s| s.as_str()).collect();
                return invalid(format!(
                    "the robot has {} root links: {}",
                    many.len(),
                    names.join(", ")
                ));
            }
        };
        // Every link must reach the root (one root and one parent each still allows a detached cycle).
        for link in &links {
            let mut at = link;
            for _ in 0..=links.len() {
                match parent.get(at) {
                    Some(j) => at = &j.parent.link,
                    None => break,
                }
            }
            if at != &root {
                return invalid(format!("link `{link}` is on a cycle"));
            }
        }
        let mimics = mimics(&parent)?;
        Ok(Self {
            name: robot.name,
            root,
            links,
            parent,
            mimics,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// The link no joint moves.
    pub fn root(&self) -> &str {
        &self.root
    }

    pub fn links(&self) -> &[String] {
        &self.links
    }

    /// Links that are no joint's parent, in document order.
    pub fn leaves(&self) -> Vec<&str> {
        self.links
            .iter()
            .filter(|l| !self.parent.values().any(|j| &j.parent.link == *l))
            .map(String::as_str)
            .collect()
    }

    /// The chain from the root to `tip`.
    pub fn chain(&self, tip: &str) -> Result<Chain, KinematicsError> {
        self.chain_between(&self.root, tip)
    }

    /// The chain from `base` to `tip`; `base` must be an ancestor of `tip` (or `tip` itself).
    pub fn chain_between(&self, base: &str, tip: &str) -> Result<Chain, KinematicsError> {
        for link in [base, tip] {
            if !self.links.iter().any(|l| l == link) {
                return Err(KinematicsError::UnknownLink {
                    link: link.to_string(),
                    known: self.links.join(", "),
                });
            }
        }
        let mut path = Vec::new();
        let mut at = tip;
        while at != base {
            let Some(joint) = self.parent.get(at) else {
                return Err(KinematicsError::NotAncestor {
                    base: base.to_string(),
                    tip: tip.to_string(),
                });
            };
            let mut step = path_joint(joint)?;
            if step.kind.is_some() {
                step.mimic = self.mimics.get(&joint.name).cloned();
            }
            path.push(step);
            at = &joint.parent.link;
        }
        path.reverse();
        Chain::build(base.to_string(), tip.to_string(), path)
    }
}

/// What drives each moving joint that has a `<mimic>`: `q = m * q_master + o`, followed
/// through mimics of mimics (`m = m1 * m2`, `o = m1 * o2 + o1`) to a joint that mimics none.
/// Refused: a joint name used twice, a mimic of an unknown or fixed joint, a cycle of mimics.
fn mimics(
    parent: &HashMap<String, urdf_rs::Joint>,
) -> Result<HashMap<String, Mimic>, KinematicsError> {
    let mut by_name: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    for joint in parent.values() {
        if by_name.insert(&joint.name, joint).is_some() {
            return Err(KinematicsError::Urdf(format!(
                "joint `{}` is defined twice",
                joint.name
            )));
        }
    }
    let mut joints: Vec<&urdf_rs::Joint> = parent.values().collect();
    joints.sort_by(|a, b| a.name.cmp(&b.name));
    let mut resolved = HashMap::new();
    for joint in joints {
        let Some(first) = &joint.mimic else { continue };
        if path_joint(joint)?.kind.is_none() {
            continue;
        }
        let bad = |reason: String| KinematicsError::BadMimic {
            joint: joint.name.clone(),
            reason,
        };
        let (mut multiplier, mut offset) = (1.0, 0.0);
        let mut mimic = Some(first);
        let mut at = joint;
        let mut seen = vec![joint.name.as_str()];
        while let Some(m) = mimic {
            let Some(&master) = by_name.get(m.joint.as_str()) else {
                return Err(bad(format!("unknown joint `{}`", m.joint)));
            };
            if seen.contains(&master.name.as_str()) {
                return Err(bad(format!(
                    "in a cycle of mimics: {} -> {}",
                    seen.join(" -> "),
                    master.name
                )));
            }
            seen.push(&master.name);
            // q_at = k * q_master + c, so q = multiplier * (k q_master + c) + offset.
            let (k, c) = (m.multiplier.unwrap_or(1.0), m.offset.unwrap_or(0.0));
            offset += multiplier * c;
            multiplier *= k;
            at = master;
            mimic = master.mimic.as_ref();
        }
        let driver = path_joint(at)?;
        let Some(kind) = driver.kind else {
            return Err(bad(format!("`{}`, a fixed joint", at.name)));
        };
        if !multiplier.is_finite() || !offset.is_finite() {
            return Err(bad(format!(
                "`{}` with multiplier {multiplier} and offset {offset}",
                at.name
            )));
        }
        let master = JointInfo {
            name: at.name.clone(),
            kind,
            range: driver.range,
        };
        resolved.insert(
            joint.name.clone(),
            Mimic {
                master,
                multiplier,
                offset,
            },
        );
    }
    Ok(resolved)
}

fn path_joint(joint: &urdf_rs::Joint) -> Result<PathJoint, KinematicsError> {
    use urdf_rs::JointType as T;
    let kind = match joint.joint_type {
        T::Revolute => Some(JointKind::Revolute),
        T::Continuous => Some(JointKind::Continuous),
        T::Prismatic => Some(JointKind::Prismatic),
        T::Fixed => None,
        ref other => {
            return Err(KinematicsError::UnsupportedJoint {
                joint: joint.name.clone(),
                kind: format!("{other:?}").to_lowercase(),
            });
        }
    };
    let range = match kind {
        Some(JointKind::Continuous) | None => JointRange::UNBOUNDED,
        Some(_) => {
            let (lower, upper) = (joint.limit.lower, joint.limit.upper);
            JointRange::new(lower, upper).ok_or_else(|| KinematicsError::BadLimits {
                joint: joint.name.clone(),
                lower,
                upper,
            })?
        }
    };
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !finite(&joint.origin.xyz.0) || !finite(&joint.origin.rpy.0) || !finite(&joint.axis.xyz.0) {
        return Err(KinematicsError::Urdf(format!(
            "joint `{}` has a non-finite origin or axis",
            joint.name
        )));
    }
    Ok(PathJoint {
        name: joint.name.clone(),
        kind,
        origin: Frame::from_xyz_rpy(joint.origin.xyz.0, joint.origin.rpy.0),
        axis: Vector3::from(joint.axis.xyz.0),
        range,
        mimic: None,
    })
}

/// The part of a URDF document kinematics reads (see [`RobotModel::from_urdf_str`]), each joint
/// checked so that an error names it.
fn kinematic_part(document: &str) -> Result<String, KinematicsError> {
    let invalid = |msg: String| KinematicsError::Urdf(msg);
    let mut robot: xml::Element = document
        .parse()
        .map_err(|e| invalid(format!("not an XML document: {e}")))?;
    if robot.name != "robot" {
        return Err(invalid(format!(
            "the document's root element is <{}>, not <robot>",
            robot.name
        )));
    }
    robot.children.retain_mut(|child| match child {
        xml::Xml::ElementNode(e) if e.name == "link" => {
            e.children.clear();
            true
        }
        xml::Xml::ElementNode(e) if e.name == "joint" => {
            // A limit's effort and velocity are for dynamics: one left out is not refused.
            for limit in e.children.iter_mut() {
                if let xml::Xml::ElementNode(limit) = limit
                    && limit.name == "limit"
                {
                    for attribute in ["effort", "velocity"] {
                        if limit.get_attribute(attribute, None).is_none() {
                            limit.set_attribute(attribute.into(), None, "0".into());
                        }
                    }
                }
            }
            true
        }
        _ => false,
    });
    for child in &robot.children {
        if let xml::Xml::ElementNode(joint) = child
            && joint.name == "joint"
        {
            check_joint(joint).map_err(invalid)?;
        }
    }
    Ok(robot.to_string())
}

const JOINT_TYPES: [&str; 6] = [
    "revolute",
    "continuous",
    "prismatic",
    "fixed",
    "floating",
    "planar",
];

/// What kinematics needs of one `<joint>`, or what is wrong with it, naming it.
fn check_joint(joint: &xml::Element) -> Result<(), String> {
    let Some(name) = joint.get_attribute("name", None) else {
        return Err("a <joint> has no name".into());
    };
    let ty = joint.get_attribute("type", None).unwrap_or("");
    if !JOINT_TYPES.contains(&ty) {
        return Err(format!(
            "joint `{name}`: type `{ty}` is not one of {}",
            JOINT_TYPES.join(", ")
        ));
    }
    for end in ["parent", "child"] {
        let link = joint
            .get_child(end, None)
            .and_then(|e| e.get_attribute("link", None));
        if link.is_none_or(str::is_empty) {
            return Err(format!("joint `{name}`: no <{end} link=\"...\">"));
        }
    }
    let numbers = |element: &str, attribute: &str, count: usize| -> Result<(), String> {
        let Some(text) = joint
            .get_child(element, None)
            .and_then(|e| e.get_attribute(attribute, None))
        else {
            return Ok(());
        };
        let parsed: Vec<Option<f64>> = text
            .split_whitespace()
            .map(|v| v.parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect();
        if parsed.len() == count && parsed.iter().all(Option::is_some) {
            Ok(())
        } else {
            Err(format!(
                "joint `{name}`: <{element} {attribute}=\"{text}\"> is not {count} finite \
                 number{}",
                if count == 1 { "" } else { "s" }
            ))
        }
    };
    numbers("origin", "xyz", 3)?;
    numbers("origin", "rpy", 3)?;
    numbers("axis", "xyz", 3)?;
    numbers("limit", "lower", 1)?;
    numbers("limit", "upper", 1)?;
    if let Some(mimic) = joint.get_child("mimic", None)
        && mimic.get_attribute("joint", None).is_none_or(str::is_empty)
    {
        return Err(format!("joint `{name}`: <mimic> names no joint"));
    }
    numbers("mimic", "multiplier", 1)?;
    numbers("mimic", "offset", 1)?;
    Ok(())
}
