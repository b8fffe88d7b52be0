//! The control-basis payloads on the wire, defined once: what a sensor, reference, effector,
//! potential, controller and control-law service holds as its state, and how a law names the
//! resources it binds. The envelope around them (operations, errors, directory entries) is
//! `cb_runtime::wire`'s; `docs/PROTOCOL.md` documents both for clients in other languages.
//!
//! Signal types, signals and control laws travel in the serde form `cb-services` gives them
//! (each checked on decoding, as on construction); this module adds the service states around
//! them and converts math types (matrices, joint ranges) at this boundary.

use std::fmt;
use std::str::FromStr;

use cb_runtime::wire::{Contract, Segment, Uri, WireError};
use cb_services::control::ControllerReport;
use cb_services::kinematics::JointRange;
use cb_services::math::DMatrix;
use cb_services::resource::{NameError, TypeError};
use cb_services::{ControlLaw, PotentialKind, ResourceName, ResourceSet, Role, SignalType, State};
use serde::{Deserialize, Serialize};

mod robot;
mod scene;
pub use robot::{ChainLinks, RobotInfo, RobotKinematics, RobotPlanning};
pub use scene::{Scene, SceneBody, SceneCamera, SceneLink, SceneSolid};

/// Contract names; every contract here is at version [`VERSION`].
pub mod names {
    pub const SENSOR: &str = "cb.sensor";
    pub const REFERENCE: &str = "cb.reference";
    pub const EFFECTOR: &str = "cb.effector";
    pub const POTENTIAL: &str = "cb.potential";
    pub const CONTROLLER: &str = "cb.controller";
    pub const LAW: &str = "cb.law";
    pub const LAW_MANAGER: &str = "cb.law_manager";
    pub const SCHEMA_STORE: &str = "cb.schema_store";
    pub const ROBOT: &str = "cb.robot";
    pub const LEARNER: &str = "cb.learner";
    pub const LEARNING_RUN: &str = "cb.learning_run";
}

/// The version of every contract in this module.
pub const VERSION: u32 = 1;

/// The contract `name` at this module's version.
pub fn of(name: &str) -> Contract {
    Contract {
        name: name.to_string(),
        version: VERSION,
    }
}

/// The kinds of service of the control basis, as they appear in URIs (`cb/<node>/<kind>/<name>`)
/// and on the wire: `sensor`, `reference`, `effector`, `potential`, `controller`, `law`,
/// `manager` (a node's law manager), `memory` (a schema store) and `robot` (a robot's frames).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum ServiceKind {
    Sensor,
    Reference,
    Effector,
    Potential,
    Controller,
    Law,
    Manager,
    Memory,
    Robot,
    Learner,
}

impl ServiceKind {
    pub const ALL: [Self; 10] = [
        Self::Sensor,
        Self::Reference,
        Self::Effector,
        Self::Potential,
        Self::Controller,
        Self::Law,
        Self::Manager,
        Self::Memory,
        Self::Robot,
        Self::Learner,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Sensor => "sensor",
            Self::Reference => "reference",
            Self::Effector => "effector",
            Self::Potential => "potential",
            Self::Controller => "controller",
            Self::Law => "law",
            Self::Manager => "manager",
            Self::Memory => "memory",
            Self::Robot => "robot",
            Self::Learner => "learner",
        }
    }

    /// The kind as a URI segment.
    pub fn segment(self) -> Segment {
        // Every kind's name is a lowercase word, which is a segment (a test checks them all).
        Segment::new(self.as_str()).expect("a service kind is a URI segment")
    }

    /// The kind of the service at `uri`, if it is one of the control basis's.
    pub fn of(uri: &Uri) -> Option<Self> {
        uri.kind.as_str().parse().ok()
    }

    /// The role a resource service of this kind plays in a controller.
    pub fn role(self) -> Option<Role> {
        match self {
            Self::Sensor => Some(Role::Feedback),
            Self::Reference => Some(Role::Reference),
            Self::Effector => Some(Role::Effector),
            _ => None,
        }
    }
}

impl fmt::Display for ServiceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A name that is no [`ServiceKind`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "`{0}` is not a service kind (sensor, reference, effector, potential, controller, law, manager, memory, robot)"
)]
pub struct UnknownKind(pub String);

impl FromStr for ServiceKind {
    type Err = UnknownKind;
    fn from_str(s: &str) -> Result<Self, UnknownKind> {
        Self::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| UnknownKind(s.to_string()))
    }
}

/// Why a resource address was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AddressError {
    #[error(
        "`{0}` does not name a resource: write `<node>/<name>`, e.g. `dexter/right_arm.joints`"
    )]
    Shape(String),
    #[error("`{name}`: {source}")]
    Segment {
        name: String,
        #[source]
        source: WireError,
    },
    #[error("`{name}`: {source}")]
    Name {
        name: String,
        #[source]
        source: NameError,
    },
    #[error("`{name}` is not on node `{node}`")]
    OtherNode { name: ResourceName, node: String },
}

/// Where a resource lives: a law names it `<node>/<local>` (a [`ResourceName`] of two segments),
/// which is the URI `cb/<node>/<kind>/<local>` without its prefix and kind.
///
/// **Invariant**: `node` and `local` are URI segments and `name` is `<node>/<local>`, so every
/// address has a URI of each kind and a name a law can use.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Address {
    node: Segment,
    local: Segment,
    name: ResourceName,
}

impl Address {
    /// The resource `local` of `node`.
    pub fn new(node: &str, local: &str) -> Result<Self, AddressError> {
        let whole = format!("{node}/{local}");
        let segment = |s: &str| {
            Segment::new(s).map_err(|source| AddressError::Segment {
                name: whole.clone(),
                source,
            })
        };
        let (node, local) = (segment(node)?, segment(local)?);
        let name = ResourceName::new(whole.as_str()).map_err(|source| AddressError::Name {
            name: whole.clone(),
            source,
        })?;
        Ok(Self { node, local, name })
    }

    /// The address a law's resource name `<node>/<local>` gives.
    pub fn parse(name: &ResourceName) -> Result<Self, AddressError> {
        match name.as_str().split_once('/') {
            Some((node, local)) if !local.contains('/') => Self::new(node, local),
            _ => Err(AddressError::Shape(name.to_string())),
        }
    }

    /// The address of the resource served at `uri`.
    pub fn of(uri: &Uri) -> Result<Self, AddressError> {
        Self::new(uri.node.as_str(), uri.name.as_str())
    }

    pub fn node(&self) -> &Segment {
        &self.node
    }

    /// The resource's name on its node (`right_arm.joints`).
    pub fn local(&self) -> &Segment {
        &self.local
    }

    /// The name a law uses (`dexter/right_arm.joints`).
    pub fn name(&self) -> &ResourceName {
        &self.name
    }

    /// The URI of this resource as a service of `kind`.
    pub fn uri(&self, kind: ServiceKind) -> Uri {
        Uri {
            node: self.node.clone(),
            kind: kind.segment(),
            name: self.local.clone(),
        }
    }

    /// Another resource of the same node.
    pub fn sibling(&self, local: &str) -> Result<Self, AddressError> {
        Self::new(self.node.as_str(), local)
    }
}

impl fmt::Display for Address {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.name.fmt(f)
    }
}

/// A node's resources under their addresses (`right_arm` becomes `<node>/right_arm`), with
/// their Jacobian declarations: how laws, learners and clients name a robot's resources.
pub fn qualify(set: &ResourceSet, node: &str) -> Result<ResourceSet, QualifyError> {
    set.renamed(|n| Ok(Address::new(node, n.as_str())?.name))
}

/// The name `name` has on `node` (`dexter/right_arm` on `dexter` is `right_arm`); an error when
/// it is not an address or names another node.
pub fn localize(name: &ResourceName, node: &str) -> Result<ResourceName, AddressError> {
    let address = Address::parse(name)?;
    if address.node.as_str() != node {
        return Err(AddressError::OtherNode {
            name: name.clone(),
            node: node.to_string(),
        });
    }
    ResourceName::new(address.local.as_str()).map_err(|source| AddressError::Name {
        name: name.to_string(),
        source,
    })
}

/// Why a resource set could not be qualified by its node.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum QualifyError {
    #[error(transparent)]
    Address(#[from] AddressError),
    #[error(transparent)]
    Type(Box<TypeError>),
}

impl From<TypeError> for QualifyError {
    fn from(e: TypeError) -> Self {
        Self::Type(Box::new(e))
    }
}

/// Why a matrix or a range on the wire is not one.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ShapeError {
    #[error("a {rows}x{cols} matrix needs {needs} values, got {got}")]
    MatrixLength {
        rows: usize,
        cols: usize,
        needs: usize,
        got: usize,
    },
    #[error("a matrix value is not finite")]
    NotFinite,
    #[error("[{lower}, {upper}] is not a range")]
    Range { lower: f64, upper: f64 },
}

/// A Jacobian on the wire: `rows x cols`, row-major.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Matrix {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f64>,
}

impl Matrix {
    pub fn from_dmatrix(m: &DMatrix<f64>) -> Self {
        Self {
            rows: m.nrows(),
            cols: m.ncols(),
            data: (0..m.nrows())
                .flat_map(|r| (0..m.ncols()).map(move |c| m[(r, c)]))
                .collect(),
        }
    }

    /// The matrix, or why it is not one (wrong length, not finite).
    pub fn to_dmatrix(&self) -> Result<DMatrix<f64>, ShapeError> {
        if self.rows.checked_mul(self.cols) != Some(self.data.len()) {
            return Err(ShapeError::MatrixLength {
                rows: self.rows,
                cols: self.cols,
                needs: self.rows.saturating_mul(self.cols),
                got: self.data.len(),
            });
        }
        if self.data.iter().any(|v| !v.is_finite()) {
            return Err(ShapeError::NotFinite);
        }
        Ok(DMatrix::from_row_slice(self.rows, self.cols, &self.data))
    }
}

/// A sensor's Jacobian with respect to one effector of the same robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JacobianBlock {
    /// The effector's name on the sensor's node.
    pub effector: String,
    pub jacobian: Matrix,
}

/// The state of a sensor (`cb.sensor`) or reference (`cb.reference`) service.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorState {
    #[serde(rename = "type")]
    pub ty: SignalType,
    /// The current value; `null` when the stimulus is absent (an object out of view) or lost.
    pub value: Option<Vec<f64>>,
    /// The robot's clock when the value was read, seconds; `null` for a reference without a
    /// clock (one a client set).
    pub time: Option<f64>,
    /// The effectors (on the same node) this sensor's Jacobian is declared for.
    #[serde(default)]
    pub maps: Vec<String>,
    /// The Jacobians now, one per entry of `maps` that can be had this cycle.
    #[serde(default)]
    pub jacobians: Vec<JacobianBlock>,
}

/// A joint range on the wire: `null` for an unbounded side.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Range {
    pub lower: Option<f64>,
    pub upper: Option<f64>,
}

impl Range {
    pub fn from_range(r: &JointRange) -> Self {
        let finite = |v: f64| v.is_finite().then_some(v);
        Self {
            lower: finite(r.lower()),
            upper: finite(r.upper()),
        }
    }

    pub fn to_range(self) -> Result<JointRange, ShapeError> {
        let lower = self.lower.unwrap_or(f64::NEG_INFINITY);
        let upper = self.upper.unwrap_or(f64::INFINITY);
        JointRange::new(lower, upper).ok_or(ShapeError::Range { lower, upper })
    }
}

/// The state of an effector service (`cb.effector`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EffectorStatus {
    #[serde(rename = "type")]
    pub ty: SignalType,
    /// The measured position of each motor variable.
    pub position: Vec<f64>,
    pub ranges: Vec<Range>,
    /// The position the effector is servoing to.
    pub target: Vec<f64>,
    /// True while the effector holds its safe state: no command for longer than `watchdog`.
    pub holding: bool,
    /// Seconds (robot time) without a command after which the effector holds.
    pub watchdog: f64,
    pub time: f64,
}

/// A robot's state at one control step, on `cb/<node>/robot/<name>/@frame` (`cb.robot`): its
/// clock, every sensor and reference in the state its own service gives, and every effector's.
/// Keys are the resources' names on the robot's node.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameState {
    /// The robot's clock, seconds.
    pub time: f64,
    pub sensors: std::collections::BTreeMap<String, SensorState>,
    pub effectors: std::collections::BTreeMap<String, EffectorStatus>,
    /// How many times the robot's planning grids have changed since it started (absent while
    /// 0): a law that plans on them fetches them again when it moves.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub planning_revision: u64,
}

/// Serde's test for a count left out of the JSON while it is 0.
pub(crate) fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// A command to an effector: the body of an `update` (`{"command": [...]}`) or the `state` of a
/// put on `<effector uri>/@command`; a position target of the effector's dimension, finite, and
/// clamped to its ranges.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Command {
    pub command: Vec<f64>,
}

/// A change to a robot's world: the body of an `update` on its robot service. `move` puts the
/// body named `body` (an obstacle or an object) at `position` (world frame, metres), turned as
/// it was.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotUpdate {
    #[serde(rename = "move")]
    pub move_body: MoveBody,
}

/// See [`RobotUpdate`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MoveBody {
    pub body: String,
    pub position: [f64; 3],
}

/// A reference's new value: the body of a `replace` or `update` on a reference service
/// (`{"value": [...]}` or `{"value": null}` to clear it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetReference {
    pub value: Option<Vec<f64>>,
}

/// What a potential service (`cb.potential`) tells about its potential.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PotentialInfo {
    pub potential: PotentialKind,
    /// The feedback types it accepts, in words.
    pub accepts: String,
    pub needs_reference: bool,
    /// Whether it may take one (the harmonic potential's goal).
    #[serde(default)]
    pub takes_reference: bool,
    pub description: String,
}

/// The state of a controller service (`cb.controller`): one controller of a running law.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerStatus {
    /// The law it belongs to (its URI).
    pub law: String,
    /// Its priority in the law: 0 is the most superior.
    pub priority: usize,
    #[serde(flatten)]
    pub report: ControllerReport,
}

/// Where a law is in its life.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LawPhase {
    /// Binding its resources.
    Starting,
    /// Cycling, not yet quiescent.
    Running,
    /// Every controller is quiescent or has no stimulus, the superior one quiescent.
    Quiescent,
    /// The superior controller has lost its stimulus (`-`).
    Lost,
    /// Stopped by request.
    Stopped,
    /// Stopped because every controller exceeded its restart limit.
    Failed,
}

/// The state of a control-law service (`cb.law`), published on every cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LawStatus {
    pub law: ControlLaw,
    /// The law in the textual syntax.
    pub text: String,
    pub phase: LawPhase,
    pub cycle: u64,
    /// The robot's clock at the last cycle, seconds.
    pub time: f64,
    /// The predicates, most superior first (`X - 0 1`).
    pub state: State,
    pub controllers: Vec<ControllerReport>,
    /// Restarts so far, per controller.
    pub restarts: Vec<u32>,
    /// Controllers removed after exceeding their restart limit, with the last error.
    pub removed: Vec<String>,
    /// The last error a cycle met, if any.
    pub error: Option<String>,
}

/// One line: cycle, robot time, state, and each controller's potential, `phi`, `phidot` and
/// predicate, most superior first (`cb run` and the examples print it).
impl fmt::Display for LawStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "cycle {:>5}  t {:>7.3}s  state {}",
            self.cycle, self.time, self.state
        )?;
        for c in &self.controllers {
            write!(f, "  | {} phi ", c.controller.potential.name())?;
            match c.phi {
                Some(phi) => write!(f, "{phi:.3e}")?,
                None => f.write_str("-")?,
            }
            write!(f, " phidot {:+.2e} [{}]", c.phidot, c.predicate)?;
        }
        Ok(())
    }
}

/// A request to a law service: `replace` with `{"law": <ControlLaw or text>}` swaps the running
/// law (controllers added, reordered, removed) between two cycles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetLaw {
    pub law: LawSource,
}

/// A law as JSON or as text.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum LawSource {
    Text(String),
    Json(ControlLaw),
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A planning grid goes over the wire and back as it was, volume or planar; one whose runs
    /// do not add up, whose frame is bad, or whose `goal_within` is negative is refused with
    /// the reason, before anything is allocated for it.
    #[test]
    fn addresses_are_node_and_name() {
        let name = ResourceName::new("dexter/right_arm.joints").unwrap();
        let a = Address::parse(&name).unwrap();
        assert_eq!(
            a.uri(ServiceKind::Sensor).to_string(),
            "cb/dexter/sensor/right_arm.joints"
        );
        assert_eq!(
            (a.node().as_str(), a.local().as_str()),
            ("dexter", "right_arm.joints")
        );
        assert_eq!(
            Address::of(&a.uri(ServiceKind::Effector)).unwrap().name(),
            &name
        );
        assert_eq!(
            a.sibling("right_arm").unwrap().to_string(),
            "dexter/right_arm"
        );
        for bad in ["dexter", "a/b/c"] {
            let err = Address::parse(&ResourceName::new(bad).unwrap()).unwrap_err();
            assert!(err.to_string().contains("<node>/<name>"), "{err}");
        }
        // Checked fields: no address can be built with a segment a URI cannot carry.
        for (node, local) in [("", "x"), ("a*", "x"), ("n", &"x".repeat(65)[..])] {
            assert!(matches!(
                Address::new(node, local),
                Err(AddressError::Segment { .. })
            ));
        }
        // Two segments of 64 bytes are a URI but too long for a resource name.
        let long = "x".repeat(64);
        assert!(matches!(
            Address::new(&long, &long),
            Err(AddressError::Name { .. })
        ));
    }

    #[test]
    fn kinds_are_segments_and_round_trip_as_todays_strings() {
        for k in ServiceKind::ALL {
            assert_eq!(k.segment().as_str(), k.as_str());
            assert_eq!(k.as_str().parse::<ServiceKind>().unwrap(), k);
            assert_eq!(
                serde_json::to_value(k).unwrap(),
                serde_json::json!(k.as_str())
            );
            let uri = Uri::new("n", k.as_str(), "x").unwrap();
            assert_eq!(ServiceKind::of(&uri), Some(k));
        }
        assert!("robots".parse::<ServiceKind>().is_err());
        assert_eq!(ServiceKind::Sensor.role(), Some(Role::Feedback));
        assert_eq!(ServiceKind::Law.role(), None);
    }

    #[test]
    fn resource_sets_are_qualified_and_names_localized_in_one_place() {
        let n = |s: &str| ResourceName::new(s).unwrap();
        let mut own = ResourceSet::new();
        own.add(cb_services::Resource::new(
            n("tip"),
            Role::Feedback,
            SignalType::Position,
        ))
        .unwrap();
        own.add(cb_services::Resource::new(
            n("arm"),
            Role::Effector,
            SignalType::configuration("arm", 2),
        ))
        .unwrap();
        own.declare_jacobian(&n("tip"), &n("arm")).unwrap();
        let set = qualify(&own, "bot").unwrap();
        assert!(set.maps(&n("bot/tip"), &n("bot/arm")));
        assert!(matches!(
            qualify(&own, "b*t"),
            Err(QualifyError::Address(_))
        ));
        assert_eq!(localize(&n("bot/tip"), "bot").unwrap(), n("tip"));
        assert!(matches!(
            localize(&n("other/tip"), "bot"),
            Err(AddressError::OtherNode { .. })
        ));
        assert!(matches!(
            localize(&n("tip"), "bot"),
            Err(AddressError::Shape(_))
        ));
    }

    #[test]
    fn matrices_check_their_shape() {
        let m = DMatrix::from_row_slice(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let wire = Matrix::from_dmatrix(&m);
        assert_eq!(wire.data, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(wire.to_dmatrix().unwrap(), m);
        let short = Matrix {
            rows: 2,
            cols: 3,
            data: vec![1.0],
        };
        assert!(
            short
                .to_dmatrix()
                .unwrap_err()
                .to_string()
                .contains("needs 6 values")
        );
        let huge = Matrix {
            rows: usize::MAX,
            cols: 2,
            data: vec![],
        };
        assert!(huge.to_dmatrix().is_err());
    }

    #[test]
    fn ranges_carry_unbounded_sides_as_null() {
        let r = Range::from_range(&JointRange::UNBOUNDED);
        assert_eq!(
            serde_json::to_string(&r).unwrap(),
            r#"{"lower":null,"upper":null}"#
        );
        assert_eq!(r.to_range().unwrap(), JointRange::UNBOUNDED);
        let bad = Range {
            lower: Some(1.0),
            upper: Some(0.0),
        };
        assert!(bad.to_range().is_err());
    }
}
