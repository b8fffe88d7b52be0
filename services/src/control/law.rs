//! A control law as a plain value: its controllers by priority and their step settings.

use serde::{Deserialize, Serialize};

use crate::predicate::PredicateConfig;
use crate::resource::{ControllerSpec, TypeError};

use super::compose::Projection;
use super::damping::{Damping, SettingsError};

/// Settings shared by the controllers of a law.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StepSettings {
    /// Fraction of the (damped) Newton step taken per cycle, for controllers without their own.
    pub gain: f64,
    /// Largest change of any motor variable in one cycle (radians or metres).
    pub max_step: f64,
    pub damping: Damping,
    pub predicates: PredicateConfig,
}

impl Default for StepSettings {
    fn default() -> Self {
        Self {
            gain: 0.3,
            max_step: 0.05,
            damping: Damping::default(),
            predicates: PredicateConfig::default(),
        }
    }
}

/// One controller of a law, with an optional gain of its own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LawEntry {
    #[serde(flatten)]
    pub controller: ControllerSpec,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
}

impl From<ControllerSpec> for LawEntry {
    fn from(controller: ControllerSpec) -> Self {
        Self {
            controller,
            gain: None,
        }
    }
}

/// A control law: controllers in decreasing priority (`controllers[1]` subject-to
/// `controllers[0]`, and so on). A plain value: edit it and [`BoundLaw::rebind`] between steps.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControlLaw {
    pub controllers: Vec<LawEntry>,
    #[serde(default)]
    pub projection: Projection,
    #[serde(default)]
    pub settings: StepSettings,
}

impl ControlLaw {
    /// A law of these controllers, most superior first, with default settings.
    pub fn prioritized(controllers: impl IntoIterator<Item = ControllerSpec>) -> Self {
        Self {
            controllers: controllers.into_iter().map(LawEntry::from).collect(),
            ..Self::default()
        }
    }
}

/// Why a law could not be bound.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LawError {
    #[error("a control law needs at least one controller")]
    Empty,
    #[error("controller {index} ({spec}): {source}")]
    Type {
        index: usize,
        spec: ControllerSpec,
        source: Box<TypeError>,
    },
    #[error("controller {index} appears twice in the law")]
    Repeated { index: usize },
    #[error(transparent)]
    Settings(#[from] SettingsError),
}
