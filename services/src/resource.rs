//! Typed resources and the type checking of controllers `c(phi, sigma, tau)`.
//!
//! A [`ResourceSet`] holds a robot's sensors (feedback and reference signals) and effectors (motor
//! resources), and the Jacobian mappings its model declares: "signal `s` depends on effector `e`".
//! [`ResourceSet::check`] decides whether a [`ControllerSpec`] is legal, and
//! [`ResourceSet::legal_controllers`] enumerates every legal one (the GUI's filtered lists and the
//! learner's action space).
//!
//! The rules:
//! 1. the potential accepts the feedback's type;
//! 2. a potential that needs a reference (Hooke's law) has one of the feedback's type (any
//!    sensor, feedback or reference, other than the feedback itself); the harmonic potential may
//!    have one, a goal of the same kind; the others have none;
//! 3. the effector either has the feedback's type (the potential's output is then already in
//!    motor coordinates), or the model declares a Jacobian from the effector to the feedback;
//!    conditioning and centring potentials take only the first form.

// Type errors carry the names and types their messages need (what mismatched, what would fit).
// They arise when a controller is checked, never per control cycle, so their size costs nothing.
#![allow(clippy::result_large_err)]

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::potential::PotentialKind;
use crate::signal::SignalType;

/// The name of a resource: ASCII letters, digits, `_`, `-` and `.`, segments joined by single `/`.
///
/// **Invariant**: non-empty, at most 128 bytes, of the characters above, no empty segment (so a
/// name can stand in a URI or a Zenoh key expression unchanged).
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(transparent)]
pub struct ResourceName(String);

/// Why a name was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid resource name `{name}`: {reason}")]
pub struct NameError {
    pub name: String,
    pub reason: &'static str,
}

impl ResourceName {
    pub fn new(name: impl Into<String>) -> Result<Self, NameError> {
        let name = name.into();
        let reason = if name.is_empty() {
            Some("it is empty")
        } else if name.len() > 128 {
            Some("it is longer than 128 bytes")
        } else if !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '/'))
        {
            Some("only ASCII letters, digits, `_`, `-`, `.` and `/` are allowed")
        } else if name.split('/').any(str::is_empty) {
            Some("a `/` must separate two non-empty segments")
        } else {
            None
        };
        match reason {
            Some(reason) => Err(NameError { name, reason }),
            None => Ok(Self(name)),
        }
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for ResourceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl<'de> Deserialize<'de> for ResourceName {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        ResourceName::new(String::deserialize(d)?).map_err(serde::de::Error::custom)
    }
}

impl TryFrom<&str> for ResourceName {
    type Error = NameError;
    fn try_from(s: &str) -> Result<Self, NameError> {
        Self::new(s)
    }
}

/// What a resource is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// A sensor measuring the system: usable as feedback, and as another controller's reference.
    Feedback,
    /// A sensor that only provides set-points (the image centre, a posture): reference only.
    Reference,
    /// A motor resource taking position references.
    Effector,
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Feedback => "feedback",
            Self::Reference => "reference",
            Self::Effector => "effector",
        })
    }
}

/// A named, typed sensor or effector.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Resource {
    pub name: ResourceName,
    pub role: Role,
    pub ty: SignalType,
}

impl Resource {
    pub fn new(name: ResourceName, role: Role, ty: SignalType) -> Self {
        Self { name, role, ty }
    }
}

/// A primitive controller `c(phi, sigma, tau)` named by its resources.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ControllerSpec {
    pub potential: PotentialKind,
    pub feedback: ResourceName,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<ResourceName>,
    pub effector: ResourceName,
}

impl fmt::Display for ControllerSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "c({}, {}", self.potential, self.feedback)?;
        if let Some(r) = &self.reference {
            write!(f, " - {r}")?;
        }
        write!(f, ", {})", self.effector)
    }
}

/// Why a resource set or a controller was refused. Each message names the mismatch and, where
/// there is one, what would fit.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TypeError {
    #[error("a resource named `{0}` already exists")]
    Duplicate(ResourceName),
    #[error("resource `{0}` has a type of dimension zero")]
    Empty(ResourceName),
    #[error("no resource named `{name}`{}", role_list(*.role, .known))]
    Unknown {
        name: ResourceName,
        role: Role,
        known: Vec<ResourceName>,
    },
    #[error("`{name}` is a {actual} resource, not a {expected} one{}", role_list(*.expected, .fits))]
    WrongRole {
        name: ResourceName,
        expected: Role,
        actual: Role,
        fits: Vec<ResourceName>,
    },
    #[error("potential {potential} takes {expects} as feedback, but `{feedback}` is {ty}{}", list(" feedback that fits", .fits))]
    Feedback {
        potential: PotentialKind,
        expects: &'static str,
        feedback: ResourceName,
        ty: SignalType,
        fits: Vec<ResourceName>,
    },
    #[error("potential {potential} needs a reference of type {ty}{}", list(" references that fit", .fits))]
    MissingReference {
        potential: PotentialKind,
        ty: SignalType,
        fits: Vec<ResourceName>,
    },
    #[error("potential {potential} takes no reference, but `{reference}` was given")]
    UnexpectedReference {
        potential: PotentialKind,
        reference: ResourceName,
    },
    #[error("reference `{reference}` is {ty}, but feedback `{feedback}` is {feedback_ty}{}", list(" references that fit", .fits))]
    Reference {
        reference: ResourceName,
        ty: SignalType,
        feedback: ResourceName,
        feedback_ty: SignalType,
        fits: Vec<ResourceName>,
    },
    #[error("effector `{effector}` ({ty}) neither matches feedback `{feedback}` ({feedback_ty}) nor maps to it through a declared Jacobian{}", list(" effectors that fit", .fits))]
    Effector {
        effector: ResourceName,
        ty: SignalType,
        feedback: ResourceName,
        feedback_ty: SignalType,
        fits: Vec<ResourceName>,
    },
}

fn role_list(role: Role, names: &[ResourceName]) -> String {
    list(&format!(" the {role} resources are"), names)
}

fn list(prefix: &str, names: &[ResourceName]) -> String {
    if names.is_empty() {
        format!(";{prefix}: none")
    } else {
        let names: Vec<&str> = names.iter().map(ResourceName::as_str).collect();
        format!(";{prefix}: {}", names.join(", "))
    }
}

/// How an effector reaches a controller's feedback.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EffectorMap {
    /// The effector's variables are the feedback's: the task Jacobian is the identity.
    Direct,
    /// Through the Jacobian the model declared for (feedback, effector).
    Jacobian,
}

/// A controller that passed the type check, with the types it was checked against.
#[derive(Clone, Debug, PartialEq)]
pub struct TypedController {
    pub spec: ControllerSpec,
    pub feedback_ty: SignalType,
    pub effector_ty: SignalType,
    pub map: EffectorMap,
}

/// A robot's typed resources and the Jacobian mappings of its model.
#[derive(Clone, Debug, Default)]
pub struct ResourceSet {
    resources: Vec<Resource>,
    mappings: Vec<(ResourceName, ResourceName)>,
}

impl ResourceSet {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn add(&mut self, resource: Resource) -> Result<(), TypeError> {
        if resource.ty.dim() == 0 {
            return Err(TypeError::Empty(resource.name));
        }
        if self.get(&resource.name).is_some() {
            return Err(TypeError::Duplicate(resource.name));
        }
        self.resources.push(resource);
        Ok(())
    }

    /// Declares that `signal` depends on `effector` through a Jacobian the model provides.
    pub fn declare_jacobian(
        &mut self,
        signal: &ResourceName,
        effector: &ResourceName,
    ) -> Result<(), TypeError> {
        let sensor = self.require(signal, Role::Feedback)?;
        let motor = self.require(effector, Role::Effector)?;
        let pair = (sensor.name.clone(), motor.name.clone());
        if !self.mappings.contains(&pair) {
            self.mappings.push(pair);
        }
        Ok(())
    }

    pub fn resources(&self) -> &[Resource] {
        &self.resources
    }

    /// The same resources and Jacobian declarations, each name mapped by `rename` (for example
    /// qualified by the node that serves them). Fails with `rename`'s first error, or when two
    /// names map to one.
    pub fn renamed<E: From<TypeError>>(
        &self,
        mut rename: impl FnMut(&ResourceName) -> Result<ResourceName, E>,
    ) -> Result<Self, E> {
        let mut out = Self::new();
        for r in &self.resources {
            out.add(Resource::new(rename(&r.name)?, r.role, r.ty.clone()))?;
        }
        for (s, e) in &self.mappings {
            out.declare_jacobian(&rename(s)?, &rename(e)?)?;
        }
        Ok(out)
    }

    pub fn get(&self, name: &ResourceName) -> Option<&Resource> {
        self.resources.iter().find(|r| &r.name == name)
    }

    /// Whether the model declared a Jacobian from `effector` to `signal`.
    pub fn maps(&self, signal: &ResourceName, effector: &ResourceName) -> bool {
        self.mappings
            .iter()
            .any(|(s, e)| s == signal && e == effector)
    }

    fn with_role(&self, role: Role) -> impl Iterator<Item = &Resource> {
        self.resources.iter().filter(move |r| r.role == role)
    }

    fn names<'a>(it: impl Iterator<Item = &'a Resource>) -> Vec<ResourceName> {
        it.map(|r| r.name.clone()).collect()
    }

    /// The resource `name`, which must have `role` (a feedback sensor also serves as reference).
    fn require(&self, name: &ResourceName, role: Role) -> Result<&Resource, TypeError> {
        let fits =
            |r: &Resource| r.role == role || (role == Role::Reference && r.role == Role::Feedback);
        match self.get(name) {
            None => Err(TypeError::Unknown {
                name: name.clone(),
                role,
                known: Self::names(self.resources.iter().filter(|r| fits(r))),
            }),
            Some(r) if !fits(r) => Err(TypeError::WrongRole {
                name: name.clone(),
                expected: role,
                actual: r.role,
                fits: Self::names(self.resources.iter().filter(|r| fits(r))),
            }),
            Some(r) => Ok(r),
        }
    }

    /// The sensors that can serve as a reference for `feedback`.
    fn references_for<'a>(&'a self, feedback: &'a Resource) -> impl Iterator<Item = &'a Resource> {
        self.resources.iter().filter(move |r| {
            r.role != Role::Effector && r.name != feedback.name && r.ty == feedback.ty
        })
    }

    fn effector_map(
        &self,
        potential: PotentialKind,
        feedback: &Resource,
        effector: &Resource,
    ) -> Option<EffectorMap> {
        // Direct only where values and errors share a space (not for quaternion orientations).
        if effector.ty == feedback.ty && feedback.ty.dim() == feedback.ty.error_dim() {
            Some(EffectorMap::Direct)
        } else if !potential.needs_direct_effector() && self.maps(&feedback.name, &effector.name) {
            Some(EffectorMap::Jacobian)
        } else {
            None
        }
    }

    /// Type-checks a controller.
    pub fn check(&self, spec: &ControllerSpec) -> Result<TypedController, TypeError> {
        let potential = spec.potential;
        let feedback = self.require(&spec.feedback, Role::Feedback)?;
        if !potential.accepts(&feedback.ty) {
            return Err(TypeError::Feedback {
                potential,
                expects: potential.input_description(),
                feedback: feedback.name.clone(),
                ty: feedback.ty.clone(),
                fits: Self::names(
                    self.with_role(Role::Feedback)
                        .filter(|r| potential.accepts(&r.ty)),
                ),
            });
        }
        match (&spec.reference, potential.takes_reference()) {
            (None, _) if potential.needs_reference() => {
                return Err(TypeError::MissingReference {
                    potential,
                    ty: feedback.ty.clone(),
                    fits: Self::names(self.references_for(feedback)),
                });
            }
            (Some(r), false) => {
                return Err(TypeError::UnexpectedReference {
                    potential,
                    reference: r.clone(),
                });
            }
            (Some(r), true) => {
                let reference = self.require(r, Role::Reference)?;
                if reference.ty != feedback.ty || reference.name == feedback.name {
                    return Err(TypeError::Reference {
                        reference: reference.name.clone(),
                        ty: reference.ty.clone(),
                        feedback: feedback.name.clone(),
                        feedback_ty: feedback.ty.clone(),
                        fits: Self::names(self.references_for(feedback)),
                    });
                }
            }
            (None, _) => {}
        }
        let effector = self.require(&spec.effector, Role::Effector)?;
        let Some(map) = self.effector_map(potential, feedback, effector) else {
            return Err(TypeError::Effector {
                effector: effector.name.clone(),
                ty: effector.ty.clone(),
                feedback: feedback.name.clone(),
                feedback_ty: feedback.ty.clone(),
                fits: Self::names(
                    self.with_role(Role::Effector)
                        .filter(|e| self.effector_map(potential, feedback, e).is_some()),
                ),
            });
        };
        Ok(TypedController {
            spec: spec.clone(),
            feedback_ty: feedback.ty.clone(),
            effector_ty: effector.ty.clone(),
            map,
        })
    }

    /// The feedback sensors a potential accepts (the GUI's filtered sensor box).
    pub fn fits(&self, potential: PotentialKind) -> Vec<&Resource> {
        self.with_role(Role::Feedback)
            .filter(|r| potential.accepts(&r.ty))
            .collect()
    }

    /// Every legal controller over these resources for the given potentials, in a stable order
    /// (potential, then feedback, reference and effector in the order they were added).
    pub fn legal_controllers(&self, potentials: &[PotentialKind]) -> Vec<ControllerSpec> {
        let mut out = Vec::new();
        for &potential in potentials {
            for feedback in self.fits(potential) {
                // Without a reference first where one may be left out (a harmonic field the
                // plant supplies), then each that fits.
                let references: Vec<Option<ResourceName>> = (!potential.needs_reference())
                    .then_some(None)
                    .into_iter()
                    .chain(
                        self.references_for(feedback)
                            .filter(|_| potential.takes_reference())
                            .map(|r| Some(r.name.clone())),
                    )
                    .collect();
                for reference in references {
                    for effector in self.with_role(Role::Effector) {
                        if self.effector_map(potential, feedback, effector).is_some() {
                            out.push(ControllerSpec {
                                potential,
                                feedback: feedback.name.clone(),
                                reference: reference.clone(),
                                effector: effector.name.clone(),
                            });
                        }
                    }
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signal::HeadingFrame;

    fn n(s: &str) -> ResourceName {
        ResourceName::new(s).unwrap()
    }

    /// Dexter's resources as the paper uses them.
    pub(crate) fn dexter() -> ResourceSet {
        let mut set = ResourceSet::new();
        let heading = SignalType::Heading {
            frame: HeadingFrame::ImagePlane,
        };
        let arm = SignalType::configuration("right_arm", 7);
        let head = SignalType::configuration("head", 2);
        for (name, role, ty) in [
            ("right_arm_joints", Role::Feedback, arm.clone()),
            ("hand_position", Role::Feedback, SignalType::Position),
            ("hue_position", Role::Feedback, SignalType::Position),
            ("hue_heading", Role::Feedback, heading.clone()),
            ("image_centre", Role::Reference, heading),
            ("fingertip_force", Role::Feedback, SignalType::Force),
            ("grip_force", Role::Reference, SignalType::Force),
            ("right_arm", Role::Effector, arm),
            ("head", Role::Effector, head),
        ] {
            set.add(Resource::new(n(name), role, ty)).unwrap();
        }
        set.declare_jacobian(&n("hand_position"), &n("right_arm"))
            .unwrap();
        set.declare_jacobian(&n("hue_heading"), &n("head")).unwrap();
        set
    }

    fn spec(p: PotentialKind, f: &str, r: Option<&str>, e: &str) -> ControllerSpec {
        ControllerSpec {
            potential: p,
            feedback: n(f),
            reference: r.map(n),
            effector: n(e),
        }
    }

    #[test]
    fn names_are_checked() {
        assert!(ResourceName::new("dexter/right_arm").is_ok());
        for bad in ["", "a b", "a//b", "/a", "a/", "a*", "x$y"] {
            assert!(ResourceName::new(bad).is_err(), "{bad}");
        }
        assert!(ResourceName::new("x".repeat(129)).is_err());
        assert!(serde_json::from_str::<ResourceName>("\"a b\"").is_err());
    }

    #[test]
    fn a_renamed_set_keeps_roles_types_and_jacobians() {
        let set = dexter();
        let moved = set
            .renamed(|r| {
                ResourceName::new(format!("dexter/{r}")).map_err(|_| TypeError::Empty(r.clone()))
            })
            .unwrap();
        assert_eq!(moved.resources().len(), set.resources().len());
        assert!(moved.maps(&n("dexter/hand_position"), &n("dexter/right_arm")));
        assert!(!moved.maps(&n("hand_position"), &n("right_arm")));
        assert_eq!(moved.get(&n("dexter/head")).unwrap().role, Role::Effector);
        // Two names mapped to one are refused.
        let clash = set.renamed(|_| Ok::<_, TypeError>(n("same")));
        assert!(matches!(clash, Err(TypeError::Duplicate(_))));
    }

    #[test]
    fn the_papers_controllers_are_legal() {
        let set = dexter();
        let track = spec(
            PotentialKind::Hooke,
            "hue_heading",
            Some("image_centre"),
            "head",
        );
        assert_eq!(set.check(&track).unwrap().map, EffectorMap::Jacobian);
        let reach = spec(
            PotentialKind::Hooke,
            "hand_position",
            Some("hue_position"),
            "right_arm",
        );
        assert_eq!(set.check(&reach).unwrap().map, EffectorMap::Jacobian);
        let centre = spec(
            PotentialKind::JointCentring,
            "right_arm_joints",
            None,
            "right_arm",
        );
        assert_eq!(set.check(&centre).unwrap().map, EffectorMap::Direct);
    }

    #[test]
    fn illegal_controllers_name_the_mismatch_and_what_fits() {
        let set = dexter();
        let err = set
            .check(&spec(
                PotentialKind::Hooke,
                "hand_position",
                Some("hue_position"),
                "head",
            ))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("effector `head`") && err.contains("effectors that fit: right_arm"),
            "{err}"
        );

        let err = set
            .check(&spec(
                PotentialKind::Hooke,
                "hue_heading",
                Some("hue_position"),
                "head",
            ))
            .unwrap_err()
            .to_string();
        assert!(err.contains("references that fit: image_centre"), "{err}");

        let err = set
            .check(&spec(
                PotentialKind::Manipulability,
                "hand_position",
                None,
                "right_arm",
            ))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("takes a configuration")
                && err.contains("feedback that fits: right_arm_joints"),
            "{err}"
        );

        let err = set
            .check(&spec(
                PotentialKind::Hooke,
                "hand_position",
                None,
                "right_arm",
            ))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("needs a reference of type position; references that fit: hue_position"),
            "{err}"
        );

        let err = set
            .check(&spec(
                PotentialKind::JointCentring,
                "right_arm_joints",
                Some("hue_position"),
                "right_arm",
            ))
            .unwrap_err();
        assert!(matches!(err, TypeError::UnexpectedReference { .. }));

        let err = set
            .check(&spec(
                PotentialKind::Hooke,
                "nowhere",
                Some("hue_position"),
                "right_arm",
            ))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("no resource named `nowhere`") && err.contains("hand_position"),
            "{err}"
        );

        let err = set
            .check(&spec(
                PotentialKind::Hooke,
                "image_centre",
                Some("hue_heading"),
                "head",
            ))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("is a reference resource, not a feedback one"),
            "{err}"
        );

        // Centring must act on its own joints, not through a mapping.
        let err = set
            .check(&spec(
                PotentialKind::JointCentring,
                "right_arm_joints",
                None,
                "head",
            ))
            .unwrap_err();
        assert!(matches!(err, TypeError::Effector { .. }));
        assert!(matches!(
            set.check(&spec(
                PotentialKind::Hooke,
                "hand_position",
                Some("hand_position"),
                "right_arm"
            )),
            Err(TypeError::Reference { .. })
        ));
    }

    #[test]
    fn enumeration_lists_exactly_the_legal_controllers() {
        let set = dexter();
        let all = set.legal_controllers(&PotentialKind::ALL);
        for c in &all {
            assert!(set.check(c).is_ok(), "{c}");
        }
        let shown: Vec<String> = all.iter().map(ToString::to_string).collect();
        assert_eq!(
            shown,
            vec![
                "c(hooke, hand_position - hue_position, right_arm)",
                "c(hooke, hue_heading - image_centre, head)",
                "c(manipulability, right_arm_joints, right_arm)",
                "c(joint_centring, right_arm_joints, right_arm)",
                "c(harmonic, hand_position, right_arm)",
                "c(harmonic, hand_position - hue_position, right_arm)",
            ]
        );
        // Exhaustively: nothing outside the list type-checks.
        let names: Vec<ResourceName> = set.resources().iter().map(|r| r.name.clone()).collect();
        let mut legal = 0;
        for p in PotentialKind::ALL {
            for f in &names {
                for r in names.iter().map(Some).chain([None]) {
                    for e in &names {
                        let s = ControllerSpec {
                            potential: p,
                            feedback: f.clone(),
                            reference: r.cloned(),
                            effector: e.clone(),
                        };
                        if set.check(&s).is_ok() {
                            legal += 1;
                            assert!(all.contains(&s), "{s}");
                        }
                    }
                }
            }
        }
        assert_eq!(legal, all.len());
    }

    /// Issue 5: the harmonic potential takes a position, a goal position or none, and an
    /// effector that is the position itself or maps to it (the hand through the arm, not the
    /// head).
    #[test]
    fn harmonic_controllers_are_typed() {
        let mut set = dexter();
        let reach = spec(PotentialKind::Harmonic, "hand_position", None, "right_arm");
        assert_eq!(set.check(&reach).unwrap().map, EffectorMap::Jacobian);
        let to_ball = spec(
            PotentialKind::Harmonic,
            "hand_position",
            Some("hue_position"),
            "right_arm",
        );
        assert_eq!(set.check(&to_ball).unwrap().map, EffectorMap::Jacobian);
        let err = set
            .check(&spec(
                PotentialKind::Harmonic,
                "hand_position",
                Some("hue_heading"),
                "right_arm",
            ))
            .unwrap_err();
        assert!(matches!(err, TypeError::Reference { .. }), "{err}");
        let err = set
            .check(&spec(
                PotentialKind::JointCentring,
                "right_arm_joints",
                Some("right_arm_joints"),
                "right_arm",
            ))
            .unwrap_err();
        assert!(
            matches!(err, TypeError::UnexpectedReference { .. }),
            "{err}"
        );
        let err = set
            .check(&spec(
                PotentialKind::Harmonic,
                "right_arm_joints",
                None,
                "right_arm",
            ))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("potential harmonic takes a position")
                && err.contains("feedback that fits: hand_position, hue_position"),
            "{err}"
        );
        let err = set
            .check(&spec(
                PotentialKind::Harmonic,
                "hue_position",
                None,
                "right_arm",
            ))
            .unwrap_err()
            .to_string();
        assert!(err.contains("effectors that fit: none"), "{err}");
        // A mobile base commanded in position: the effector is the feedback's own space.
        set.add(Resource::new(
            n("base_position"),
            Role::Feedback,
            SignalType::Position,
        ))
        .unwrap();
        set.add(Resource::new(
            n("base"),
            Role::Effector,
            SignalType::Position,
        ))
        .unwrap();
        let drive = spec(PotentialKind::Harmonic, "base_position", None, "base");
        assert_eq!(set.check(&drive).unwrap().map, EffectorMap::Direct);
        let legal = set.legal_controllers(&[PotentialKind::Harmonic]);
        // Each without a goal, and with each other position as its goal.
        assert_eq!(legal.len(), 4 * 3);
        assert_eq!(
            legal
                .into_iter()
                .filter(|c| c.reference.is_none())
                .collect::<Vec<_>>(),
            vec![
                reach,
                spec(PotentialKind::Harmonic, "hand_position", None, "base"),
                spec(PotentialKind::Harmonic, "hue_position", None, "base"),
                drive,
            ]
        );
        assert_eq!(
            serde_json::to_string(&PotentialKind::Harmonic).unwrap(),
            "\"harmonic\""
        );
    }

    #[test]
    fn duplicates_and_bad_mappings_are_refused() {
        let mut set = dexter();
        let dup = Resource::new(n("head"), Role::Effector, SignalType::Position);
        assert_eq!(set.add(dup), Err(TypeError::Duplicate(n("head"))));
        assert!(matches!(
            set.declare_jacobian(&n("head"), &n("right_arm")),
            Err(TypeError::WrongRole { .. })
        ));
        assert!(matches!(
            set.declare_jacobian(&n("hand_position"), &n("ghost")),
            Err(TypeError::Unknown { .. })
        ));
    }
}
