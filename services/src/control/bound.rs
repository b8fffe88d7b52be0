//! A law bound to a robot's resources and stepped against a [`Plant`]: each controller
//! evaluates itself into a [`Contribution`], and the law composes them into commands.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::harmonic::HarmonicField;
use crate::kinematics::{Chain, JointRange};
use crate::math::Point3;
use crate::math::{DVector, fit};
use crate::potential::{self, Evaluation, PotentialKind};
use crate::predicate::{PhiDot, Predicate, State};
use crate::resource::{ControllerSpec, EffectorMap, ResourceName, ResourceSet, TypedController};
use crate::signal::Signal;
use crate::world::{FieldPlanner, Occupancy};

use super::compose::{RowBasis, Task, TaskJacobian, bounded_sum_into, contributions_into};
use super::damping::{non_negative, positive};
use super::law::{ControlLaw, LawError};

/// A Jacobian a [`Plant`] lends from wherever it keeps it: a whole matrix, or some rows of a
/// larger one (a position sensor's rows of a geometric Jacobian).
pub type JacobianView<'a> = nalgebra::DMatrixView<'a, f64, nalgebra::Dyn, nalgebra::Dyn>;

/// What the robot provides each cycle. Implemented by simulators, by the actor layer over live
/// sensors, and by tests.
pub trait Plant {
    /// The current value of a sensor; `None` when its stimulus is absent or its data is lost.
    fn signal(&self, name: &ResourceName) -> Option<&Signal>;
    /// `d(signal)/d(effector)` now, `error_dim x dim`, for a declared mapping, borrowed from
    /// where the plant keeps it (`(&matrix).into()` views a whole one); `None` when it cannot
    /// be had this cycle (the controller then reads as absent).
    fn jacobian(&self, signal: &ResourceName, effector: &ResourceName) -> Option<JacobianView<'_>>;
    /// The effector's current position and joint ranges; `None` when it is not reachable.
    fn effector(&self, name: &ResourceName) -> Option<EffectorState<'_>>;
    /// The kinematic chain an effector drives (for conditioning potentials).
    fn chain(&self, _effector: &ResourceName) -> Option<&Chain> {
        None
    }
    /// The harmonic field planned over a position sensor's space (for the harmonic potential
    /// without a goal reference); `None` when there is none this cycle (the controller then
    /// reads as absent).
    fn field(&self, _feedback: &ResourceName) -> Option<&HarmonicField> {
        None
    }
    /// The occupancy of the robot's world over a position sensor's space (for the harmonic
    /// potential with a goal reference, which plans its own field on it); `None` when there is
    /// none (the controller then reads as absent). The same `Arc` while the world is unchanged.
    fn occupancy(&self, _feedback: &ResourceName) -> Option<&Arc<Occupancy>> {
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
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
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
    /// A harmonic controller's field toward its goal reference, kept between cycles.
    planner: FieldPlanner,
}

/// What one controller gives a cycle: its potential's value and gradient, and its task.
#[derive(Clone, Debug, PartialEq)]
pub struct Contribution {
    pub eval: Evaluation,
    pub task: Task,
    /// A harmonic controller outside its field's goal cell. A navigation function's one rest
    /// is its goal: where the field is flat (a cul-de-sac, far down a corridor) phi falls
    /// slowly enough to look quiescent, so such a controller reads active, not converged.
    pub away: bool,
}

impl BoundController {
    pub fn spec(&self) -> &ControllerSpec {
        &self.typed.spec
    }

    /// How many fields a harmonic controller with a goal reference has planned (0 for others).
    pub fn plans(&self) -> u64 {
        self.planner.plans()
    }

    /// Evaluates the controller on the plant: `None` when its stimulus, effector or Jacobian is
    /// not available this cycle. A harmonic controller with a goal plans its field here when
    /// the goal's cell or the world's occupancy changed (see [`FieldPlanner`]).
    pub fn evaluate(&mut self, plant: &dyn Plant) -> Result<Option<Contribution>, StepError> {
        let mut out = Contribution::empty();
        Ok(self.evaluate_into(plant, &mut out)?.then_some(out))
    }

    /// [`evaluate`](Self::evaluate) into `out`, reusing its storage: `Ok(false)` when the
    /// controller reads absent (and `out` is then meaningless). For Hooke's law and joint
    /// centring it allocates nothing once `out` has held this controller's contribution; the
    /// harmonic and manipulability potentials still allocate their own evaluations.
    pub fn evaluate_into(
        &mut self,
        plant: &dyn Plant,
        out: &mut Contribution,
    ) -> Result<bool, StepError> {
        let c = &self.typed;
        let spec = &c.spec;
        let bad = |name: &ResourceName, reason: String| StepError::Plant {
            name: name.clone(),
            reason,
        };
        let Some(feedback) = plant.signal(&spec.feedback) else {
            return Ok(false);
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
                None => return Ok(false),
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
            return Ok(false);
        };
        check_effector(&spec.effector, &effector, self.dim)?;
        let Contribution { eval, task, away } = out;
        *away = false;
        // The harmonic controller descends its field's direction by a bounded step, not along
        // the log-form gradient itself (see `HarmonicField::descent`).
        let mut descent = None;
        match (spec.potential, reference) {
            (PotentialKind::Hooke, Some(r)) => potential::hooke_between_into(feedback, r, eval)
                .map_err(|e| bad(&spec.feedback, e.to_string()))?,
            (PotentialKind::Harmonic, goal) => {
                let field = match goal {
                    None => plant.field(&spec.feedback),
                    // A goal the planner refuses (outside the grid, no free cell near it) is
                    // no stimulus; so is a world the plant has no occupancy of.
                    Some(goal) => plant.occupancy(&spec.feedback).and_then(|occupancy| {
                        let v = goal.values();
                        let point = Point3::new(v[0], v[1], v[2]);
                        self.planner.field(occupancy, &point).ok().map(|f| &**f)
                    }),
                };
                let Some(field) = field else {
                    return Ok(false);
                };
                // Outside the grid, in an occupied cell or cut off from the goal the field has
                // no value: no stimulus, like a lost sensor.
                let Ok(e) = potential::harmonic(field, feedback.values()) else {
                    return Ok(false);
                };
                let v = feedback.values();
                *away = field
                    .frame()
                    .cell_of(&Point3::new(v[0], v[1], v[2]))
                    .and_then(|c| field.potential().grid().get(c))
                    != Some(crate::harmonic::CellState::Goal);
                descent = Some(field.descent(&e));
                *eval = e;
            }
            (PotentialKind::JointCentring, _) => {
                if effector.ranges.len() != feedback.values().len() {
                    return Err(bad(
                        &spec.effector,
                        "its ranges do not match the feedback configuration".into(),
                    ));
                }
                potential::joint_centring_into(feedback.values(), effector.ranges, eval)
                    .map_err(|e| bad(&spec.effector, e.to_string()))?
            }
            (PotentialKind::Manipulability, _) => {
                let chain = plant.chain(&spec.effector).ok_or_else(|| {
                    bad(
                        &spec.effector,
                        "the plant has no kinematic chain for it".into(),
                    )
                })?;
                *eval = potential::manipulability(chain, feedback.values())
                    .map_err(|e| bad(&spec.feedback, e.to_string()))?;
            }
            (PotentialKind::Hooke, None) => {
                unreachable!("the type check requires Hooke's reference")
            }
        }
        match c.map {
            EffectorMap::Direct => {
                task.jacobian = TaskJacobian::Identity {
                    offset: self.offset,
                }
            }
            EffectorMap::Jacobian => {
                let Some(j) = plant.jacobian(&spec.feedback, &spec.effector) else {
                    return Ok(false);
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
                match &mut task.jacobian {
                    TaskJacobian::Block { offset, block } if block.shape() == j.shape() => {
                        *offset = self.offset;
                        block.copy_from(&j);
                    }
                    other => {
                        *other = TaskJacobian::Block {
                            offset: self.offset,
                            block: j.into_owned(),
                        }
                    }
                }
            }
        }
        match descent {
            Some(d) => task.gradient = d,
            None => {
                fit(&mut task.gradient, eval.gradient.len());
                task.gradient.copy_from(&eval.gradient);
            }
        }
        task.gain = self.gain;
        Ok(true)
    }
}

impl Contribution {
    /// A contribution to fill in with [`BoundController::evaluate_into`] (allocates nothing).
    pub fn empty() -> Self {
        Self {
            eval: Evaluation::empty(),
            task: Task::empty(),
            away: false,
        }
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
    scratch: Scratch,
}

/// The buffers of a step, sized on the first cycles and reused: after those, a step of Hooke
/// and joint-centring controllers allocates nothing.
#[derive(Clone, Debug)]
struct Scratch {
    /// One per controller, by priority; `present[i]` when controller `i` has a stimulus.
    contributions: Vec<Contribution>,
    present: Vec<bool>,
    /// Each present task's projected step (the first entries; see `contributions_into`).
    parts: Vec<DVector<f64>>,
    basis: RowBasis,
    dtau: DVector<f64>,
    locked: Vec<bool>,
}

impl Scratch {
    fn new(controllers: usize, dim: usize) -> Self {
        Self {
            contributions: (0..controllers).map(|_| Contribution::empty()).collect(),
            present: vec![false; controllers],
            parts: Vec::with_capacity(controllers),
            basis: RowBasis::new(dim),
            dtau: DVector::zeros(dim),
            locked: vec![false; dim],
        }
    }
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
        non_negative("the stall test's deviations", s.predicates.stall)?;
        non_negative("the stall test's window", s.predicates.window)?;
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
                planner: FieldPlanner::default(),
            });
        }
        let phidot = vec![PhiDot::new(); controllers.len()];
        let scratch = Scratch::new(controllers.len(), dim);
        Ok(Self {
            law,
            controllers,
            motors,
            dim,
            phidot,
            scratch,
        })
    }

    /// Replaces the law between steps; controllers that stay keep their `phidot` history and
    /// their planned field.
    pub fn rebind(&mut self, law: ControlLaw, resources: &ResourceSet) -> Result<(), LawError> {
        let mut next = Self::bind(law, resources)?;
        for (i, c) in next.controllers.iter_mut().enumerate() {
            if let Some(j) = self
                .controllers
                .iter()
                .position(|o| o.typed.spec == c.typed.spec)
            {
                next.phidot[i] = self.phidot[j].clone();
                c.planner = self.controllers[j].planner.clone();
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

    /// Composes the present tasks, bounds the step by priority, and handles joint limits by
    /// locking: a joint the step would drive past a limit stops and drops out of every task, and
    /// the rest is composed again, so the other joints take over its share instead of the law
    /// stalling against the limit. At most one pass per motor variable. The step is left in
    /// `scratch.dtau`.
    fn limited_step(&mut self, plant: &dyn Plant) {
        let settings = &self.law.settings;
        let Scratch {
            contributions,
            present,
            parts,
            basis,
            dtau,
            locked,
        } = &mut self.scratch;
        locked.fill(false);
        loop {
            let tasks = contributions
                .iter()
                .zip(present.iter())
                .filter(|(_, p)| **p)
                .map(|(c, _)| &c.task);
            let k = contributions_into(tasks, self.law.projection, &settings.damping, basis, parts);
            bounded_sum_into(&parts[..k], settings.max_step, dtau);
            let mut newly = false;
            for motor in &self.motors {
                let Some(state) = plant.effector(&motor.name) else {
                    continue;
                };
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
                return;
            }
            for (c, _) in contributions
                .iter_mut()
                .zip(present.iter())
                .filter(|(_, p)| **p)
            {
                c.task.lock(locked);
            }
        }
    }

    /// Runs one control cycle `dt` seconds after the previous one: every controller evaluated
    /// in turn, then [`compose`](Self::compose)d.
    pub fn step(&mut self, plant: &dyn Plant, dt: f64) -> Result<Step, StepError> {
        let mut out = Step::default();
        self.step_into(plant, dt, &mut out)?;
        Ok(out)
    }

    /// [`step`](Self::step) into `out`, reusing its storage and the law's own buffers: with
    /// Hooke and joint-centring controllers, a cycle allocates nothing once the first cycles
    /// have sized them (when `out` is the previous cycle's step). On error `out` is left
    /// partly written.
    pub fn step_into(
        &mut self,
        plant: &dyn Plant,
        dt: f64,
        out: &mut Step,
    ) -> Result<(), StepError> {
        for (i, c) in self.controllers.iter_mut().enumerate() {
            self.scratch.present[i] = c.evaluate_into(plant, &mut self.scratch.contributions[i])?;
        }
        self.compose_present(plant, dt, out)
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
        assert_eq!(
            contributions.len(),
            self.controllers.len(),
            "one contribution per controller"
        );
        for (i, c) in contributions.into_iter().enumerate() {
            self.scratch.present[i] = c.is_some();
            if let Some(c) = c {
                self.scratch.contributions[i] = c;
            }
        }
        let mut out = Step::default();
        self.compose_present(plant, dt, &mut out)?;
        Ok(out)
    }

    /// Composes what `scratch.contributions` and `scratch.present` hold into `out`.
    fn compose_present(
        &mut self,
        plant: &dyn Plant,
        dt: f64,
        out: &mut Step,
    ) -> Result<(), StepError> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(StepError::Period(dt));
        }
        for motor in &self.motors {
            if let Some(state) = plant.effector(&motor.name) {
                check_effector(&motor.name, &state, motor.dim)?;
            }
        }
        self.limited_step(plant);
        let dtau = &self.scratch.dtau;
        if dtau.iter().any(|v| !v.is_finite()) {
            return Err(StepError::NotFinite);
        }
        let settings = self.law.settings;
        let max_step = settings.max_step;
        let mut written = 0;
        for motor in &self.motors {
            let Some(state) = plant.effector(&motor.name) else {
                continue;
            };
            if out
                .commands
                .get(written)
                .is_none_or(|c| c.effector != motor.name)
            {
                out.commands.truncate(written);
                out.commands.push(EffectorCommand {
                    effector: motor.name.clone(),
                    position: Vec::with_capacity(motor.dim),
                });
            }
            let position = &mut out.commands[written].position;
            position.clear();
            position.extend(
                state
                    .position
                    .iter()
                    .zip(state.ranges)
                    .zip(dtau.rows(motor.offset, motor.dim).iter())
                    .map(|((q, r), d)| r.clamp(q + d).clamp(q - max_step, q + max_step)),
            );
            written += 1;
        }
        out.commands.truncate(written);

        out.controllers.truncate(self.controllers.len());
        out.state.0.clear();
        for (i, controller) in self.controllers.iter().enumerate() {
            let estimator = &mut self.phidot[i];
            let phi = self.scratch.present[i].then(|| self.scratch.contributions[i].eval.phi);
            let predicate = match phi {
                Some(phi) => {
                    estimator.update(phi, dt, &settings.predicates);
                    match estimator.predicate() {
                        Predicate::Converged if self.scratch.contributions[i].away => {
                            Predicate::Active
                        }
                        p => p,
                    }
                }
                None => {
                    estimator.reset();
                    Predicate::Absent
                }
            };
            let spec = &controller.typed.spec;
            let phidot = estimator.rate();
            match out.controllers.get_mut(i) {
                Some(r) if &r.controller == spec => {
                    r.phi = phi;
                    r.phidot = phidot;
                    r.predicate = predicate;
                }
                _ => {
                    let report = ControllerReport {
                        controller: spec.clone(),
                        phi,
                        phidot,
                        predicate,
                    };
                    if i < out.controllers.len() {
                        out.controllers[i] = report;
                    } else {
                        out.controllers.push(report);
                    }
                }
            }
            out.state.0.push(predicate);
        }
        Ok(())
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
