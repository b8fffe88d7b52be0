use proptest::prelude::*;

use super::*;
use crate::kinematics::RobotModel;
use crate::math::Vector3;
use crate::math::{DMatrix, DVector};
use crate::plant::ChainPlant;
use crate::potential::PotentialKind;
use crate::predicate::Predicate;
use crate::resource::ControllerSpec;
use crate::resource::ResourceName;
use crate::signal::Signal;

pub(super) fn name(s: &str) -> ResourceName {
    ResourceName::new(s).unwrap()
}

fn panda_plant(q: &[f64]) -> ChainPlant {
    let model = RobotModel::from_urdf_str(include_str!("../../../models/panda.urdf")).unwrap();
    ChainPlant::new(model.chain("panda_hand").unwrap(), "arm", q).unwrap()
}

fn reach(goal: &str) -> ControllerSpec {
    ControllerSpec {
        potential: PotentialKind::Hooke,
        feedback: name("arm/position"),
        reference: Some(name(goal)),
        effector: name("arm"),
    }
}

fn orient(goal: &str) -> ControllerSpec {
    ControllerSpec {
        potential: PotentialKind::Hooke,
        feedback: name("arm/orientation"),
        reference: Some(name(goal)),
        effector: name("arm"),
    }
}

pub(super) fn centring() -> ControllerSpec {
    ControllerSpec {
        potential: PotentialKind::JointCentring,
        feedback: name("arm/joints"),
        reference: None,
        effector: name("arm"),
    }
}

/// The Panda at a comfortable posture with a position reference `goal/position`.
fn arm_with_goal(goal: [f64; 3]) -> ChainPlant {
    let mut plant = panda_plant(&[0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0]);
    let goal = Signal::position(&Vector3::from(goal)).unwrap();
    plant.set_reference("goal/position", goal).unwrap();
    plant
}

/// Joint values in the middle 80% of the Panda's ranges.
fn panda_q() -> impl Strategy<Value = Vec<f64>> {
    let chain = panda_plant(&[0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0])
        .chain()
        .clone();
    chain
        .joints()
        .iter()
        .map(|j| {
            let (lo, hi) = (j.range.lower(), j.range.upper());
            let pad = 0.1 * (hi - lo);
            (lo + pad)..=(hi - pad)
        })
        .collect::<Vec<_>>()
}

/// A random full-width task: `m` rows over `n` motor variables.
fn task_strategy(n: usize) -> impl Strategy<Value = Task> {
    (1usize..=4, 0.1f64..1.0).prop_flat_map(move |(m, gain)| {
        (
            prop::collection::vec(-1.0f64..1.0, m * n),
            prop::collection::vec(-1.0f64..1.0, m),
        )
            .prop_map(move |(j, g)| Task {
                gradient: DVector::from_vec(g),
                jacobian: TaskJacobian::Block {
                    offset: 0,
                    block: DMatrix::from_row_slice(m, n, &j),
                },
                gain,
            })
    })
}

fn tasks_strategy() -> impl Strategy<Value = (usize, Vec<Task>)> {
    (2usize..=9).prop_flat_map(|n| (Just(n), prop::collection::vec(task_strategy(n), 2..=4)))
}

/// What the superior `k` sees of a step: its task motion (strict) or its potential's rate (paper).
fn seen_by(task: &Task, n: usize, projection: Projection, dtau: &DVector<f64>) -> DVector<f64> {
    match projection {
        Projection::Task => task.motion(dtau),
        Projection::Gradient => DVector::from_element(1, task.gradient_row(n).dot(dtau)),
    }
}

proptest! {
    #![proptest_config(crate::test_config(256))]

    /// (a) Inferior objectives do not change any superior's first-order motion, n levels deep, in
    /// both projections: adding the inferiors below level k leaves what level k sees unchanged.
    #[test]
    fn inferiors_do_not_disturb_superiors((n, tasks) in tasks_strategy(), strict in any::<bool>()) {
        let projection = if strict { Projection::Task } else { Projection::Gradient };
        let damping = Damping::default();
        let all = compose(&tasks, n, projection, &damping);
        for k in 0..tasks.len() {
            let upto = compose(&tasks[..=k], n, projection, &damping);
            for (j, superior) in tasks[..=k].iter().enumerate() {
                let (a, b) = (seen_by(superior, n, projection, &all), seen_by(superior, n, projection, &upto));
                prop_assert!((&a - &b).norm() < 1e-9 * (1.0 + b.norm()), "level {j} moved: {a} vs {b}");
            }
        }
    }

    /// (a) on the 7-DOF arm: position, orientation and centring in strict mode.
    #[test]
    fn strict_mode_on_the_arm(q in panda_q(), goal in panda_q()) {
        let mut plant = panda_plant(&q);
        let target = panda_plant(&goal);
        plant.set_reference("goal/position", Signal::position(target.kinematics().position()).unwrap()).unwrap();
        plant.set_reference("goal/orientation", Signal::orientation(&target.kinematics().orientation()).unwrap()).unwrap();
        let mut law = ControlLaw::prioritized([reach("goal/position"), orient("goal/orientation"), centring()]);
        law.projection = Projection::Task;
        let bound = BoundLaw::bind(law, &plant.resources()).unwrap();
        let tasks: Vec<Task> = bound.controllers().iter().cloned().map(|mut c| c.evaluate(&plant).unwrap().unwrap().task).collect();
        let d = Damping::default();
        let all = compose(&tasks, 7, Projection::Task, &d);
        let first = compose(&tasks[..1], 7, Projection::Task, &d);
        let two = compose(&tasks[..2], 7, Projection::Task, &d);
        prop_assert!((tasks[0].motion(&all) - tasks[0].motion(&first)).norm() < 1e-9);
        prop_assert!((tasks[1].motion(&all) - tasks[1].motion(&two)).norm() < 1e-9);

        // The same through a whole bounded step: the step bound never slows the superior down
        // to make room for inferiors.
        let resources = plant.resources();
        let mut full = bound;
        let mut alone = BoundLaw::bind(
            ControlLaw { controllers: vec![reach("goal/position").into()], projection: Projection::Task, ..ControlLaw::default() },
            &resources,
        ).unwrap();
        let moved = |step: &Step| DVector::from_iterator(7, step.commands[0].position.iter().zip(plant.q()).map(|(a, b)| a - b));
        let (a, b) = (moved(&full.step(&plant, 0.01).unwrap()), moved(&alone.step(&plant, 0.01).unwrap()));
        prop_assert!((tasks[0].motion(&a) - tasks[0].motion(&b)).norm() < 1e-9, "bounded superior motion changed");
    }

    /// (b) No NaN or inf, and `|J# g| <= |g| / threshold`, on rank-deficient Jacobians.
    #[test]
    fn damped_solve_is_bounded_on_singular_jacobians(
        n in 2usize..=8,
        rows in prop::collection::vec(prop::collection::vec(-1.0f64..1.0, 8), 1..=3),
        g in prop::collection::vec(-10.0f64..10.0, 6),
        copies in 1usize..=2,
    ) {
        // Repeat rows (exactly dependent), so J is singular whenever copies > 1 or m > n.
        let base: Vec<&Vec<f64>> = rows.iter().flat_map(|r| std::iter::repeat_n(r, copies)).collect();
        let m = base.len();
        let j = DMatrix::from_fn(m, n, |r, c| base[r][c]);
        let g = DVector::from_iterator(m, g.iter().copied().cycle().take(m));
        let d = Damping::default();
        let x = damped_solve(&j, &g, &d);
        prop_assert!(x.iter().all(|v| v.is_finite()));
        prop_assert!(x.norm() <= g.norm() / d.threshold() * (1.0 + 1e-9), "{} > {}", x.norm(), g.norm() / d.threshold());
    }
}

/// The damped least-squares step by the eigendecomposition of the Gram matrix, as the rule in
/// [`Damping`] states it: the reference the stack solve is checked against.
fn damped_solve_by_eigen(j: &DMatrix<f64>, g: &DVector<f64>, damping: &Damping) -> DVector<f64> {
    let (m, n) = j.shape();
    let wide = m <= n;
    let gram = if wide {
        j * j.transpose()
    } else {
        j.transpose() * j
    };
    let eig = gram.symmetric_eigen();
    let smallest = eig.eigenvalues.min().max(0.0);
    let l2 = damping.lambda_squared(smallest.sqrt());
    let rhs = if wide { g.clone() } else { j.transpose() * g };
    let mut y = eig.eigenvectors.transpose() * rhs;
    for (yi, &ev) in y.iter_mut().zip(eig.eigenvalues.iter()) {
        *yi /= ev.max(0.0) + l2;
    }
    let x = &eig.eigenvectors * y;
    if wide { j.transpose() * x } else { x }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// The stack solve (Cholesky, with the threshold test) is the damped least-squares step of
    /// the rule, wide and tall, well conditioned, near singular and singular, for Gram matrices
    /// of every fixed size and a larger one.
    #[test]
    fn damped_solve_agrees_with_the_eigendecomposition(
        m in 1usize..=8,
        n in 1usize..=9,
        values in prop::collection::vec(-1.0f64..1.0, 72),
        g in prop::collection::vec(-5.0f64..5.0, 8),
        scale in prop::sample::select(vec![1.0, 0.1, 0.03, 1e-3, 0.0]),
        dependent in any::<bool>(),
    ) {
        // Scaling the last row (or making it a copy of the first) moves the smallest singular
        // value through the damping threshold (0.05) and down to zero.
        let j = DMatrix::from_fn(m, n, |r, c| {
            if r + 1 == m && m > 1 {
                if dependent { values[c] } else { scale * values[r * 9 + c] }
            } else {
                values[r * 9 + c]
            }
        });
        let g = DVector::from_iterator(m, g.iter().copied().take(m));
        let d = Damping::default();
        let want = damped_solve_by_eigen(&j, &g, &d);
        let mut got = vec![f64::NAN; n];
        damped_solve_into(&j, g.as_slice(), &d, &mut got);
        let got = DVector::from_vec(got);
        prop_assert!(got.iter().all(|v| v.is_finite()));
        prop_assert!(
            (&got - &want).norm() <= 1e-9 * (1.0 + want.norm()),
            "{got} against {want}"
        );
    }
}

/// `step_into` reusing the previous cycle's step gives what `step` gives, cycle after cycle,
/// while a sensor is lost and found again and after the law is rebound with other controllers.
#[test]
fn a_reused_step_is_the_same_as_a_new_one() {
    let mut plant = panda_plant(&[0.3, -0.4, 0.2, -1.8, 0.1, 1.6, 0.5]);
    let goal = Signal::position(&Vector3::new(0.4, 0.2, 0.5)).unwrap();
    plant.set_reference("goal/position", goal).unwrap();
    let up = plant.kinematics().orientation();
    plant
        .set_reference("goal/orientation", Signal::orientation(&up).unwrap())
        .unwrap();
    let law = ControlLaw::prioritized([
        reach("goal/position"),
        orient("goal/orientation"),
        centring(),
    ]);
    let mut reused = BoundLaw::bind(law.clone(), &plant.resources()).unwrap();
    let mut fresh = BoundLaw::bind(law, &plant.resources()).unwrap();
    let mut out = Step::default();
    for cycle in 0..60 {
        if cycle == 40 {
            let other = ControlLaw::prioritized([centring(), reach("goal/position")]);
            reused.rebind(other.clone(), &plant.resources()).unwrap();
            fresh.rebind(other, &plant.resources()).unwrap();
        }
        let blind = (10..15).contains(&cycle);
        let (want, got) = if blind {
            let want = fresh.step(&Blind(&plant), 0.01).unwrap();
            reused.step_into(&Blind(&plant), 0.01, &mut out).unwrap();
            (want, &out)
        } else {
            let want = fresh.step(&plant, 0.01).unwrap();
            reused.step_into(&plant, 0.01, &mut out).unwrap();
            (want, &out)
        };
        assert_eq!(&want, got, "cycle {cycle}");
        plant.apply(&want).unwrap();
    }
}

/// (b) At an exact singularity (the arm stretched straight) and with zero gradients, every step is
/// finite and within the step bound.
#[test]
fn stretched_arm_and_zero_gradients_give_finite_bounded_steps() {
    let model = RobotModel::from_urdf_str(include_str!("../../../models/elbow.urdf")).unwrap();
    let mut plant = ChainPlant::new(model.chain("tip").unwrap(), "arm", &[0.2, -0.3, 0.0]).unwrap();
    let j = plant.jacobian(&name("arm/position"), &name("arm")).unwrap();
    assert!(
        j.svd(false, false).singular_values.min() < 1e-12,
        "the stretched arm is singular"
    );
    // Goals along the singular direction (out of reach), across it, and exactly here.
    let here = *plant.kinematics().position();
    let outward = here * 1.5;
    let across = here + Vector3::new(0.0, 0.0, 0.3);
    for (k, goal) in [outward, across, here].iter().enumerate() {
        plant
            .set_reference(&format!("goal{k}"), Signal::position(goal).unwrap())
            .unwrap();
    }
    for k in 0..3 {
        for projection in [Projection::Gradient, Projection::Task] {
            let mut law = ControlLaw::prioritized([reach(&format!("goal{k}")), centring()]);
            law.projection = projection;
            let mut bound = BoundLaw::bind(law, &plant.resources()).unwrap();
            let step = bound.step(&plant, 0.01).unwrap();
            let q = &step.commands[0].position;
            assert!(q.iter().all(|v| v.is_finite()), "{q:?}");
            for (a, b) in q.iter().zip(plant.q()) {
                assert!((a - b).abs() <= bound.law().settings.max_step + 1e-12);
            }
            assert!(
                step.controllers
                    .iter()
                    .all(|c| c.phi.is_some_and(f64::is_finite))
            );
        }
    }
    // A Jacobian of zeros (a stimulus the effector cannot move) gives a zero step.
    let zero = Task {
        gradient: DVector::from_element(3, 1.0),
        jacobian: TaskJacobian::Block {
            offset: 0,
            block: DMatrix::zeros(3, 7),
        },
        gain: 1.0,
    };
    assert_eq!(zero.step(7, &Damping::default()), DVector::zeros(7));
}

/// Equation 1 of the paper: with two controllers, the composite is the superior's step plus the
/// inferior's projected by `I - J_sup# J_sup`, `J_sup` the superior's gradient row.
#[test]
fn gradient_mode_is_equation_one() {
    let n = 5;
    let sup = Task {
        gradient: DVector::from_vec(vec![0.3, -0.2]),
        jacobian: TaskJacobian::Block {
            offset: 0,
            block: DMatrix::from_fn(2, n, |r, c| ((r * 7 + c * 3) % 5) as f64 - 2.0),
        },
        gain: 0.5,
    };
    let inf = Task {
        gradient: DVector::from_vec(vec![1.0, 0.5, -0.5, 0.2, 0.1]),
        jacobian: TaskJacobian::Identity { offset: 0 },
        gain: 0.2,
    };
    let d = Damping::default();
    let row = sup.gradient_row(n);
    let pinv = &row / row.norm_squared();
    let nullspace = DMatrix::identity(n, n) - &pinv * row.transpose();
    let expected = sup.step(n, &d) + nullspace * inf.step(n, &d);
    let got = compose(&[sup, inf], n, Projection::Gradient, &d);
    assert!((got - expected).norm() < 1e-12);
}

/// Controllers on disjoint effectors do not constrain each other.
#[test]
fn disjoint_effectors_run_concurrently() {
    let a = Task {
        gradient: DVector::from_vec(vec![1.0, 2.0]),
        jacobian: TaskJacobian::Identity { offset: 0 },
        gain: 0.5,
    };
    let b = Task {
        gradient: DVector::from_vec(vec![-1.0, 0.5, 3.0]),
        jacobian: TaskJacobian::Identity { offset: 2 },
        gain: 0.5,
    };
    let d = Damping::default();
    for projection in [Projection::Gradient, Projection::Task] {
        let both = compose(&[a.clone(), b.clone()], 5, projection, &d);
        assert!((both - (a.step(5, &d) + b.step(5, &d))).norm() < 1e-12);
    }
}

/// Runs a law on a plant until every controller is quiescent or `max` steps pass.
fn run(plant: &mut ChainPlant, law: ControlLaw, max: usize) -> (BoundLaw, Vec<Step>) {
    let mut bound = BoundLaw::bind(law, &plant.resources()).unwrap();
    let mut steps = Vec::new();
    for _ in 0..max {
        let step = bound.step(plant, 0.01).unwrap();
        let max_step = bound.law().settings.max_step;
        for ((cmd, q), j) in step.commands[0]
            .position
            .iter()
            .zip(plant.q())
            .zip(plant.chain().joints())
        {
            assert!(
                (cmd - q).abs() <= max_step + 1e-12,
                "a joint moved more than the step bound"
            );
            assert_eq!(j.range.clamp(*cmd), *cmd, "a command left the joint range");
        }
        plant.apply(&step).unwrap();
        let done = step
            .controllers
            .iter()
            .all(|c| c.predicate == Predicate::Converged);
        steps.push(step);
        if done {
            break;
        }
    }
    (bound, steps)
}

proptest! {
    #![proptest_config(crate::test_config(24))]

    /// (c) A 7-DOF reach converges to within 1 mm from random starts, and joint centring
    /// subject-to it (strict projection) leaves the arm better centred than the reach alone.
    #[test]
    fn reach_converges_and_centring_improves(start in panda_q(), goal in panda_q()) {
        let target = *panda_plant(&goal).kinematics().position();
        let mut results = Vec::new();
        for with_centring in [false, true] {
            let mut plant = panda_plant(&start);
            plant.set_reference("goal/position", Signal::position(&target).unwrap()).unwrap();
            let mut law = if with_centring { ControlLaw::prioritized([reach("goal/position"), centring()]) } else { ControlLaw::prioritized([reach("goal/position")]) };
            law.projection = Projection::Task;
            let (_, steps) = run(&mut plant, law, 1500);
            let error = (plant.kinematics().position() - target).norm();
            prop_assert!(error < 1e-3, "reach ended {error} m away after {} steps", steps.len());
            prop_assert_eq!(steps.last().unwrap().controllers[0].predicate, Predicate::Converged);
            let ranges = plant.chain().ranges();
            results.push(crate::potential::joint_centring(plant.q(), &ranges)
                    .unwrap()
                    .phi);
        }
        prop_assert!(results[1] < results[0], "centring {} is not below reach alone {}", results[1], results[0]);
    }
}

#[test]
fn bad_laws_and_bad_plant_data_are_refused() {
    let plant = arm_with_goal([0.4, 0.0, 0.5]);
    let resources = plant.resources();
    assert_eq!(
        BoundLaw::bind(ControlLaw::default(), &resources).unwrap_err(),
        LawError::Empty
    );
    let twice = ControlLaw::prioritized([reach("goal/position"), reach("goal/position")]);
    assert_eq!(
        BoundLaw::bind(twice, &resources).unwrap_err(),
        LawError::Repeated { index: 1 }
    );
    let ill = ControlLaw::prioritized([ControllerSpec {
        reference: None,
        ..reach("goal/position")
    }]);
    let err = BoundLaw::bind(ill, &resources).unwrap_err().to_string();
    assert!(
        err.starts_with(
            "controller 0 (c(hooke, arm/position, arm)): potential hooke needs a reference"
        ),
        "{err}"
    );
    let mut law = ControlLaw::prioritized([reach("goal/position")]);
    law.settings.gain = f64::NAN;
    assert!(matches!(
        BoundLaw::bind(law.clone(), &resources),
        Err(LawError::Settings(_))
    ));
    law.settings.gain = 0.3;
    // The stall test's settings: at least zero (zero turns it off), finite.
    for (stall, window) in [
        (-1.0, 0.25),
        (f64::NAN, 0.25),
        (3.0, -0.1),
        (3.0, f64::INFINITY),
    ] {
        let mut bad = law.clone();
        bad.settings.predicates.stall = stall;
        bad.settings.predicates.window = window;
        let err = BoundLaw::bind(bad, &resources).unwrap_err().to_string();
        assert!(
            err.contains("must be a finite number of at least zero"),
            "{err}"
        );
    }
    let mut off = law.clone();
    off.settings.predicates.stall = 0.0;
    assert!(BoundLaw::bind(off, &resources).is_ok());
    let mut bound = BoundLaw::bind(law.clone(), &resources).unwrap();
    assert_eq!(bound.step(&plant, 0.0).unwrap_err(), StepError::Period(0.0));
    assert!(bound.step(&plant, f64::NAN).is_err());
    // Damping with max below threshold is refused, also when it arrives as JSON.
    assert!(Damping::new(0.1, 0.05).is_err());
    let json = r#"{"controllers":[],"settings":{"damping":{"threshold":0.1,"max":0.01}}}"#;
    assert!(serde_json::from_str::<ControlLaw>(json).is_err());
    // A plant that gives a reference of the wrong type is an error, not a guess.
    let mut mistyped = plant.clone();
    mistyped
        .set_reference(
            "goal/position",
            Signal::new(crate::signal::SignalType::Force, vec![0.0; 3]).unwrap(),
        )
        .unwrap();
    let err = bound.step(&mistyped, 0.01).unwrap_err();
    assert!(
        err.to_string()
            .contains("the plant gave a force signal for a position reference"),
        "{err}"
    );
}

/// A plant that has lost a sensor: the controller reads `-` and the effector holds.
struct Blind<'a>(&'a ChainPlant);

impl Plant for Blind<'_> {
    fn signal(&self, name: &ResourceName) -> Option<&Signal> {
        if name.as_str() == "arm/position" {
            None
        } else {
            self.0.signal(name)
        }
    }
    fn jacobian(&self, s: &ResourceName, e: &ResourceName) -> Option<JacobianView<'_>> {
        self.0.jacobian(s, e)
    }
    fn effector(&self, name: &ResourceName) -> Option<EffectorState<'_>> {
        self.0.effector(name)
    }
}

#[test]
fn a_lost_sensor_reads_absent_and_the_effector_holds() {
    let plant = arm_with_goal([0.4, 0.1, 0.5]);
    let law = ControlLaw::prioritized([reach("goal/position")]);
    let mut bound = BoundLaw::bind(law, &plant.resources()).unwrap();
    let step = bound.step(&Blind(&plant), 0.01).unwrap();
    assert_eq!(step.state.to_string(), "-");
    assert_eq!(step.controllers[0].phi, None);
    assert_eq!(step.commands[0].position, plant.q());
    let step = bound.step(&plant, 0.01).unwrap();
    assert_eq!(step.state.to_string(), "0");
}

/// A law is a plain value: edit it between steps; controllers that stay keep their history.
#[test]
fn laws_can_change_while_running() {
    let mut plant = arm_with_goal([0.4, 0.1, 0.5]);
    let resources = plant.resources();
    let law = ControlLaw::prioritized([reach("goal/position")]);
    let json = serde_json::to_string(&law).unwrap();
    assert_eq!(serde_json::from_str::<ControlLaw>(&json).unwrap(), law);
    let mut bound = BoundLaw::bind(law, &resources).unwrap();
    for _ in 0..5 {
        let step = bound.step(&plant, 0.01).unwrap();
        plant.apply(&step).unwrap();
    }
    let before = bound.phidot[0].clone();
    let mut edited = bound.law().clone();
    edited.controllers.push(centring().into());
    edited.settings.gain = 0.5;
    bound.rebind(edited, &resources).unwrap();
    assert_eq!(bound.phidot[0], before);
    let step = bound.step(&plant, 0.01).unwrap();
    assert_eq!(step.controllers.len(), 2);
    // A bad edit is refused and the running law is kept.
    let bad = ControlLaw::prioritized([ControllerSpec {
        effector: name("nope"),
        ..centring()
    }]);
    assert!(bound.rebind(bad, &resources).is_err());
    assert_eq!(bound.law().controllers.len(), 2);
}

/// Joint-limit locking: with the base joint at its limit, a reach that the base would make alone
/// is taken over by the other joints, and the base stays within its range.
#[test]
fn joints_at_a_limit_are_locked_and_the_others_take_over() {
    let upper = 2.8973;
    let start = [upper, -0.3, 0.0, -2.0, 0.0, 1.8, 0.5];
    let mut plant = panda_plant(&start);
    let here = *plant.kinematics().position();
    // Where turning the base 0.3 rad further (past its limit) would take the hand.
    let goal = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3) * here;
    plant
        .set_reference("goal/position", Signal::position(&goal).unwrap())
        .unwrap();
    let law = ControlLaw::prioritized([reach("goal/position"), centring()]);
    let (_, steps) = run(&mut plant, law, 2000);
    assert!(plant.q()[0] <= upper);
    let error = (plant.kinematics().position() - goal).norm();
    let initial = (here - goal).norm();
    assert!(
        error < 0.2 * initial,
        "the other joints did not take over: {error} of {initial} left after {} steps",
        steps.len()
    );
}
