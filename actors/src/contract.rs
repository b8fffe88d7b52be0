//! The control-basis payloads on the wire, defined once: what a sensor, reference, effector,
//! potential, controller and control-law service holds as its state, and how a law names the
//! resources it binds. The envelope around them (operations, errors, directory entries) is
//! `cb_runtime::wire`'s; `docs/PROTOCOL.md` documents both for clients in other languages.
//!
//! Signal types, signals and control laws travel in the serde form `cb-services` gives them
//! (each checked on decoding, as on construction); this module adds the service states around
//! them and converts math types (matrices, joint ranges) at this boundary.

use cb_runtime::wire::{Contract, Uri};
use cb_services::control::ControllerReport;
use cb_services::kinematics::JointRange;
use cb_services::math::DMatrix;
use cb_services::{ControlLaw, PotentialKind, ResourceName, Role, SignalType};
use serde::{Deserialize, Serialize};

/// The service kinds of the control basis, as they appear in URIs (`cb/<node>/<kind>/<name>`).
pub mod kind {
    pub const SENSOR: &str = "sensor";
    pub const REFERENCE: &str = "reference";
    pub const EFFECTOR: &str = "effector";
    pub const POTENTIAL: &str = "potential";
    pub const CONTROLLER: &str = "controller";
    pub const LAW: &str = "law";
    /// Every kind that names a typed resource a controller can bind.
    pub const RESOURCES: [&str; 3] = [SENSOR, REFERENCE, EFFECTOR];
}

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
}

/// The version of every contract in this module.
pub const VERSION: u32 = 1;

pub(crate) fn of(name: &str) -> Contract {
    Contract {
        name: name.to_string(),
        version: VERSION,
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
    #[error("`{name}`: {reason}")]
    Segment { name: String, reason: String },
}

/// Where a resource of a law lives: the law names it `<node>/<name>` (a [`ResourceName`] of two
/// segments), which is the URI `cb/<node>/<kind>/<name>` without its prefix and kind.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Address {
    pub node: String,
    pub name: String,
}

impl Address {
    pub fn parse(name: &ResourceName) -> Result<Self, AddressError> {
        let mut parts = name.as_str().split('/');
        let (Some(node), Some(local), None) = (parts.next(), parts.next(), parts.next()) else {
            return Err(AddressError::Shape(name.to_string()));
        };
        // Both halves must be URI segments (checked by building one).
        Uri::new(node, kind::SENSOR, local).map_err(|e| AddressError::Segment {
            name: name.to_string(),
            reason: e.to_string(),
        })?;
        Ok(Self {
            node: node.to_string(),
            name: local.to_string(),
        })
    }

    /// The URI of this resource as a service of `kind`.
    pub fn uri(&self, kind: &str) -> Uri {
        Uri::new(&self.node, kind, &self.name).expect("both segments were checked by parse")
    }

    /// The name a law uses for the resource served at `uri`.
    pub fn of(uri: &Uri) -> ResourceName {
        ResourceName::new(format!("{}/{}", uri.node, uri.name))
            .expect("two URI segments make a resource name")
    }
}

/// The role a resource service of `kind` plays in a controller.
pub fn role_of(kind: &str) -> Option<Role> {
    match kind {
        kind::SENSOR => Some(Role::Feedback),
        kind::REFERENCE => Some(Role::Reference),
        kind::EFFECTOR => Some(Role::Effector),
        _ => None,
    }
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
    pub fn to_dmatrix(&self) -> Result<DMatrix<f64>, String> {
        if self.rows.checked_mul(self.cols) != Some(self.data.len()) {
            return Err(format!(
                "a {}x{} matrix needs {} values, got {}",
                self.rows,
                self.cols,
                self.rows.saturating_mul(self.cols),
                self.data.len()
            ));
        }
        if self.data.iter().any(|v| !v.is_finite()) {
            return Err("a matrix value is not finite".into());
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

    pub fn to_range(self) -> Result<JointRange, String> {
        let lower = self.lower.unwrap_or(f64::NEG_INFINITY);
        let upper = self.upper.unwrap_or(f64::INFINITY);
        JointRange::new(lower, upper).ok_or_else(|| format!("[{lower}, {upper}] is not a range"))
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

/// A command to an effector: the body of an `update` (`{"command": [...]}`), a position target
/// of the effector's dimension, finite and within its ranges (clamped).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Command {
    pub command: Vec<f64>,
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
    pub state: String,
    pub controllers: Vec<ControllerReport>,
    /// Restarts so far, per controller.
    pub restarts: Vec<u32>,
    /// Controllers removed after exceeding their restart limit, with the last error.
    pub removed: Vec<String>,
    /// The last error a cycle met, if any.
    pub error: Option<String>,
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

    #[test]
    fn addresses_are_node_and_name() {
        let name = ResourceName::new("dexter/right_arm.joints").unwrap();
        let a = Address::parse(&name).unwrap();
        assert_eq!(
            a.uri(kind::SENSOR).to_string(),
            "cb/dexter/sensor/right_arm.joints"
        );
        assert_eq!(Address::of(&a.uri(kind::EFFECTOR)), name);
        for bad in ["dexter", "a/b/c"] {
            let err = Address::parse(&ResourceName::new(bad).unwrap()).unwrap_err();
            assert!(err.to_string().contains("<node>/<name>"), "{err}");
        }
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
        assert!(short.to_dmatrix().unwrap_err().contains("needs 6 values"));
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
