//! A law bound to a robot's resources and stepped against a [`Plant`]: each controller
//! evaluates itself into a [`Contribution`], and the law composes them into commands.

use serde::{Deserialize, Serialize};

use crate::harmonic::HarmonicField;
use crate::kinematics::{Chain, JointRange};
use crate::math::{DMatrix, DVector};
use crate::potential::{self, Evaluation, PotentialKind};
use crate::predicate::{PhiDot, Predicate, State};
use crate::resource::{ControllerSpec, EffectorMap, ResourceName, ResourceSet, TypedController};
use crate::signal::Signal;

use super::compose::{Task, TaskJacobian, bounded_sum, contributions};
use super::damping::positive;
use super::law::{ControlLaw, LawError};

/// What the robot provides each cycle. Implemented by simulators, by the actor layer over live
/// sensors, and by tests.
pub trait Plant {
    /// The current value of a sensor; `None` when its stimulus is absent or its data is lost.
    fn signal(&self, name: &ResourceName) -> Option<&Signal>;
    /// `d(signal)/d(effector)` now, `error_dim x dim`, for a declared mapping; `None` when it
    /// cannot be had this cycle (the controller then reads as absent).
    fn jacobian(&self, signal: &ResourceName, effector: &ResourceName) -> Option<DMatrix<f64>>;
    /// The effector's current position and joint ranges; `None` when it is not reachable.
    fn effector(&self, name: &ResourceName) -> Option<EffectorState<'_>>;
    /// The kinematic chain an effector drives (for conditioning potentials).
    fn chain(&self, _effector: &ResourceName) -> Option<&Chain> {
        None
    }
    /// The harmonic field planned over a position sensor's space (for the harmonic potential);
    /// `None` when there is none this cycle (the controller then reads as absent).
    fn field(&self, _feedback: &ResourceName) -> Option<&HarmonicField> {
        None
    }
}

/// An effector's state as a plant reports it.
#[derive(Clone, Copy, Debug)]
pub struct EffectorState<'a> {
    pub position: &'a [f64],
    pub ranges: &'a [JointRange],
}

/// Why a step could not be computed: the plant broke its contract. Missing data is not an
/// error (the controllers concerned read as absent); inconsistent data is.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StepError {
    #[error("`{name}`: {reason}")]
    Plant { name: ResourceName, reason: String },
    #[error("the step period must be a finite number above zero, got {0}")]
    Period(f64),
    #[error("the step is not finite (a signal or Jacobian too large to compute with)")]
    NotFinite,
}

/// One controller's outcome in a step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerReport {
    pub controller: ControllerSpec,
    /// `None` when the stimulus was absent.
    pub phi: Option<f64>,
    pub phidot: f64,
    pub predicate: Predicate,
}

/// A position reference for one effector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EffectorCommand {
    pub effector: ResourceName,
    pub position: Vec<f64>,
}

/// The outcome of one control cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Commands for every effector that was reachable (those with no active controller hold).
    pub commands: Vec<EffectorCommand>,
    pub controllers: Vec<ControllerReport>,
    pub state: State,
}

#[derive(Clone, Debug)]
struct Motor {
    name: ResourceName,
    offset: usize,
    dim: usize,
}

/// One controller of a bound law, with all it needs to evaluate itself on a plant: its typed
/// spec, where its effector sits in the law's motor space, and its gain. A controller actor owns
/// one; the law composes what they give.
#[derive(Clone, Debug)]
pub struct BoundController {
    typed: TypedController,
    offset: usize,
    dim: usize,
    gain: f64,
}

/// What one controller gives a cycle: its potential's value and gradient, and its task.
#[derive(Clone, Debug, PartialEq)]
pub struct Contribution {
    pub eval: Evaluation,
    pub task: Task,
}

impl BoundController {
    pub fn spec(&self) -> &ControllerSpec {
        &self.typed.spec
    }

    /// Evaluates the controller on the plant: `None` when its stimulus, effector or Jacobian is
    /// not available this cycle.
    pub fn evaluate(&self, plant: &dyn Plant) -> Result<Option<Contribution>, StepError> {
        let c = &self.typed;
        let spec = &c.spec;
        let bad = |name: &ResourceName, reason: String| StepError::Plant {
            name: name.clone(),
            reason,
        };
        let Some(feedback) = plant.signal(&spec.feedback) else {
            return Ok(None);
        };
        if feedback.ty() != &c.feedback_ty {
            return Err(bad(
                &spec.feedback,
                format!(
                    "the plant gave a {} signal for a {} sensor",
                    feedback.ty(),
                    c.feedback_ty
                ),
            ));
        }
        let reference = match &spec.reference {
            None => None,
            Some(r) => match plant.signal(r) {
                None => return Ok(None),
                Some(s) if s.ty() != &c.feedback_ty => {
                    return Err(bad(
                        r,
                        format!(
                            "the plant gave a {} signal for a {} reference",
                            s.ty(),
                            c.feedback_ty
                        ),
                    ));
                }
                Some(s) => Some(s),
            },
        };
        let Some(effector) = plant.effector(&spec.effector) else {
            return Ok(None);
        };
        check_effector(&spec.effector, &effector, self.dim)?;
        // The harmonic controller descends its field's direction by a bounded step, not along
        // the log-form gradient itself (see `HarmonicField::descent`).
        let mut descent = None;
        let eval = match (spec.potential, reference) {
            (PotentialKind::Hooke, Some(r)) => potential::hooke_between(feedback, r)
                .map_err(|e| bad(&spec.feedback, e.to_string()))?,
            (PotentialKind::Harmonic, _) => {
                let Some(field) = plant.field(&spec.feedback) else {
                    return Ok(None);
                };
                // Outside the grid, in an occupied cell or cut off from the goal the field has
                // no value: no stimulus, like a lost sensor.
                let Ok(eval) = potential::harmonic(field, feedback.values()) else {
                    return Ok(None);
                };
                descent = Some(field.descent(&eval));
                eval
            }
            (PotentialKind::JointCentring, _) => {
                if effector.ranges.len() != feedback.values().len() {
                    return Err(bad(
                        &spec.effector,
                        "its ranges do not match the feedback configuration".into(),
                    ));
                }
                potential::joint_centring(feedback.values(), effector.ranges)
                    .map_err(|e| bad(&spec.effector, e.to_string()))?
            }
            (PotentialKind::Manipulability, _) => {
                let chain = plant.chain(&spec.effector).ok_or_else(|| {
                    bad(
                        &spec.effector,
                        "the plant has no kinematic chain for it".into(),
                    )
                })?;
                potential::manipulability(chain, feedback.values())
                    .map_err(|e| bad(&spec.feedback, e.to_string()))?
            }
            (PotentialKind::Hooke, None) => {
                unreachable!("the type check requires Hooke's reference")
            }
        };
        let jacobian = match c.map {
            EffectorMap::Direct => TaskJacobian::Identity {
                offset: self.offset,
            },
            EffectorMap::Jacobian => {
                let Some(j) = plant.jacobian(&spec.feedback, &spec.effector) else {
                    return Ok(None);
                };
                let m = c.feedback_ty.error_dim();
                if j.shape() != (m, self.dim) {
                    return Err(bad(
                        &spec.feedback,
                        format!(
                            "its Jacobian is {}x{}, expected {m}x{}",
                            j.nrows(),
                            j.ncols(),
                            self.dim
                        ),
                    ));
                }
                if j.iter().any(|v| !v.is_finite()) {
                    return Err(bad(&spec.feedback, "its Jacobian is not finite".into()));
                }
                TaskJacobian::Block {
                    offset: self.offset,
                    block: j,
                }
            }
        };
        let gradient = descent.unwrap_or_else(|| eval.gradient.clone());
        let task = Task {
            gradient,
            jacobian,
            gain: self.gain,
        };
        Ok(Some(Contribution { eval, task }))
    }
}

/// A control law bound to a resource set: type-checked, with its motor space laid out and the
/// `phidot` history of each controller.
#[derive(Clone, Debug)]
pub struct BoundLaw {
    law: ControlLaw,
    controllers: Vec<BoundController>,
    motors: Vec<Motor>,
    dim: usize,
    pub(super) phidot: Vec<PhiDot>,
}

impl BoundLaw {
    pub fn bind(law: ControlLaw, resources: &ResourceSet) -> Result<Self, LawError> {
        if law.controllers.is_empty() {
            return Err(LawError::Empty);
        }
        let s = &law.settings;
        positive("the gain", s.gain)?;
        positive("the step bound", s.max_step)?;
        positive("the quiescence threshold", s.predicates.epsilon)?;
        let mut controllers = Vec::with_capacity(law.controllers.len());
        let mut motors: Vec<Motor> = Vec::new();
        let mut dim = 0;
        for (index, entry) in law.controllers.iter().enumerate() {
            if let Some(g) = entry.gain {
                positive("a controller's gain", g)?;
            }
            if law.controllers[..index]
                .iter()
                .any(|e| e.controller == entry.controller)
            {
                return Err(LawError::Repeated { index });
            }
            let typed = resources
                .check(&entry.controller)
                .map_err(|source| LawError::Type {
                    index,
                    spec: entry.controller.clone(),
                    source: Box::new(source),
                })?;
            if !motors.iter().any(|m| m.name == typed.spec.effector) {
                let d = typed.effector_ty.dim();
                motors.push(Motor {
                    name: typed.spec.effector.clone(),
                    offset: dim,
                    dim: d,
                });
                dim += d;
            }
            let motor = motors
                .iter()
                .find(|m| m.name == typed.spec.effector)
                .expect("just added");
            let (offset, d) = (motor.offset, motor.dim);
            controllers.push(BoundController {
                typed,
                offset,
                dim: d,
                gain: entry.gain.unwrap_or(s.gain),
            });
        }
        let phidot = vec![PhiDot::new(); controllers.len()];
        Ok(Self {
            law,
            controllers,
            motors,
            dim,
            phidot,
        })
    }

    /// Replaces the law between steps; controllers that stay keep their `phidot` history.
    pub fn rebind(&mut self, law: ControlLaw, resources: &ResourceSet) -> Result<(), LawError> {
        let mut next = Self::bind(law, resources)?;
        for (i, c) in next.controllers.iter().enumerate() {
            if let Some(j) = self
                .controllers
                .iter()
                .position(|o| o.typed.spec == c.typed.spec)
            {
                next.phidot[i] = self.phidot[j].clone();
            }
        }
        *self = next;
        Ok(())
    }

    pub fn law(&self) -> &ControlLaw {
        &self.law
    }

    /// The dimension of the motor space (all effectors of the law).
    pub fn motor_dim(&self) -> usize {
        self.dim
    }

    /// The law's controllers, by priority, each able to evaluate itself.
    pub fn controllers(&self) -> &[BoundController] {
        &self.controllers
    }

    /// Composes the tasks, bounds the step by priority, and handles joint limits by locking: a
    /// joint the step would drive past a limit stops and drops out of every task, and the rest is
    /// composed again, so the other joints take over its share instead of the law stalling against
    /// the limit. At most one pass per motor variable.
    fn limited_step(&self, tasks: &[Task], states: &[Option<EffectorState<'_>>]) -> DVector<f64> {
        let settings = &self.law.settings;
        let mut locked = vec![false; self.dim];
        let mut tasks = tasks.to_vec();
        loop {
            let parts = contributions(&tasks, self.dim, self.law.projection, &settings.damping);
            let dtau = bounded_sum(&parts, self.dim, settings.max_step);
            let mut newly = false;
            for (motor, state) in self.motors.iter().zip(states) {
                let Some(state) = state else { continue };
                for (k, (q, r)) in state.position.iter().zip(state.ranges).enumerate() {
                    let i = motor.offset + k;
                    let target = q + dtau[i];
                    if !locked[i] && dtau[i] != 0.0 && r.clamp(target) != target {
                        locked[i] = true;
                        newly = true;
                    }
                }
            }
            if !newly {
                return dtau;
            }
            for task in &mut tasks {
                task.lock(&locked);
            }
        }
    }

    /// Runs one control cycle `dt` seconds after the previous one: every controller evaluated
    /// in turn, then [`compose`](Self::compose)d.
    pub fn step(&mut self, plant: &dyn Plant, dt: f64) -> Result<Step, StepError> {
        let contributions = self
            .controllers
            .iter()
            .map(|c| c.evaluate(plant))
            .collect::<Result<Vec<_>, _>>()?;
        self.compose(contributions, plant, dt)
    }

    /// Composes the controllers' contributions (one per controller, by priority: `None` without
    /// stimulus) into the cycle's step: nullspace projection, step bounds by priority, joint
    /// limits, commands from the plant's effector states, and each controller's predicate.
    pub fn compose(
        &mut self,
        contributions: Vec<Option<Contribution>>,
        plant: &dyn Plant,
        dt: f64,
    ) -> Result<Step, StepError> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(StepError::Period(dt));
        }
        assert_eq!(
            contributions.len(),
            self.controllers.len(),
            "one contribution per controller"
        );
        let settings = self.law.settings;
        let mut tasks = Vec::with_capacity(self.controllers.len());
        let mut phis = Vec::with_capacity(self.controllers.len());
        for c in contributions {
            match c {
                Some(Contribution { eval, task }) => {
                    phis.push(Some(eval.phi));
                    tasks.push(task);
                }
                None => phis.push(None),
            }
        }
        let mut states = Vec::with_capacity(self.motors.len());
        for motor in &self.motors {
            let state = plant.effector(&motor.name);
            if let Some(state) = &state {
                check_effector(&motor.name, state, motor.dim)?;
            }
            states.push(state);
        }
        let dtau = self.limited_step(&tasks, &states);
        if dtau.iter().any(|v| !v.is_finite()) {
            return Err(StepError::NotFinite);
        }
        let max_step = settings.max_step;
        let commands = self
            .motors
            .iter()
            .zip(&states)
            .filter_map(|(motor, state)| {
                let state = state.as_ref()?;
                let position = state
                    .position
                    .iter()
                    .zip(state.ranges)
                    .zip(dtau.rows(motor.offset, motor.dim).iter())
                    .map(|((q, r), d)| r.clamp(q + d).clamp(q - max_step, q + max_step))
                    .collect();
                Some(EffectorCommand {
                    effector: motor.name.clone(),
                    position,
                })
            })
            .collect();

        let mut reports = Vec::with_capacity(self.controllers.len());
        for (i, phi) in phis.into_iter().enumerate() {
            let estimator = &mut self.phidot[i];
            let predicate = match phi {
                Some(phi) => {
                    estimator.update(phi, dt, &settings.predicates);
                    estimator.predicate()
                }
                None => {
                    estimator.reset();
                    Predicate::Absent
                }
            };
            reports.push(ControllerReport {
                controller: self.controllers[i].typed.spec.clone(),
                phi,
                phidot: estimator.rate(),
                predicate,
            });
        }
        let state = State(reports.iter().map(|r| r.predicate).collect());
        Ok(Step {
            commands,
            controllers: reports,
            state,
        })
    }
}

fn check_effector(
    name: &ResourceName,
    state: &EffectorState<'_>,
    dim: usize,
) -> Result<(), StepError> {
    let reason = if state.position.len() != dim || state.ranges.len() != dim {
        format!(
            "the plant reported {} positions and {} ranges for an effector of {dim}",
            state.position.len(),
            state.ranges.len()
        )
    } else if state.position.iter().any(|v| !v.is_finite()) {
        "its position is not finite".to_string()
    } else {
        return Ok(());
    };
    Err(StepError::Plant {
        name: name.clone(),
        reason,
    })
}
