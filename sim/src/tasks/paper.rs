//! The two programs of the paper's section V as blank schemas and tasks: SEARCHTRACK (look for
//! the red cue, keep it centred) and REACHGRAB (SEARCHTRACK as an action, reach and grab
//! assembled). `specs/searchtrack.toml` and `specs/reachgrab.toml` state the same schemas (a
//! test holds them equal).

use cb_actors::spec::learning_law;

use super::*;

fn name(s: &str) -> ResourceName {
    ResourceName::new(s).expect("valid resource names")
}

pub(super) fn state(text: &str) -> State {
    text.parse().expect("valid states")
}

fn pattern(text: &str) -> StatePattern {
    text.parse().expect("valid state patterns")
}

/// The SEARCHTRACK task: reach `1`, a little cost per action.
pub fn searchtrack_task() -> Task {
    Task {
        goals: vec![pattern("1")],
        goal_reward: 1.0,
        step_reward: -0.1,
        max_actions: 8,
    }
}

/// Whether a table's greedy policy is SEARCHTRACK's optimal one: search while the ball is not in
/// view, track once it is.
pub fn searchtrack_optimal(table: &Table) -> bool {
    table.greedy(&state("-"), &[0, 1]) == Some(0) && table.greedy(&state("X"), &[0, 1]) == Some(1)
}

/// SEARCHTRACK, not yet learned, on `kind`'s `camera` (`left_camera`, `right_camera`, uBot-5's
/// `camera`). Its state is the predicate of `track = hooke(<camera>.red, centre, head)`; its
/// actions are `search`, Hooke's law on the head's joints to a `glance` drawn where the red cue
/// was centred before (uniformly over the table's span while there are none), and `track`.
///
/// A camera the robot does not have (or a name no resource can have) is refused, naming the
/// robot's cameras.
pub fn searchtrack_schema(model: &Model, camera: &str) -> Result<Schema, BindError> {
    let node = model.name();
    let sim = Sim::new(model, model.default_world(), SimConfig::default())?;
    let cue = ResourceName::new(format!("{camera}.red")).ok().filter(|n| {
        sim.resources()
            .get(n)
            .is_some_and(|r| r.role == Role::Feedback)
    });
    if cue.is_none() {
        let cameras: Vec<String> = sim
            .resources()
            .resources()
            .iter()
            .filter(|r| r.role == Role::Feedback)
            .filter_map(|r| r.name.as_str().strip_suffix(".red").map(str::to_string))
            .collect();
        return Err(BindError::Camera {
            camera: camera.to_string(),
            robot: node.to_string(),
            cameras,
        });
    }
    let law = |t: &str| learning_law(syntax::parse(t).expect("a checked camera's laws parse"));
    let track = law(&format!(
        "hooke({node}/{camera}.red, {node}/centre, {node}/head)"
    ));
    let reference =
        |n: &str, ty: SignalType| Resource::new(name(&format!("{node}/{n}")), Role::Reference, ty);
    Ok(Schema {
        version: SCHEMA_VERSION,
        name: "searchtrack".into(),
        state: vec![Element::Controller {
            controller: track.controllers[0].controller.clone(),
        }],
        actions: vec![
            Action::Law {
                name: "search".into(),
                law: law(&format!(
                    "hooke({node}/head.joints, {node}/glance, {node}/head)"
                )),
                limit: None,
            },
            Action::Law {
                name: "track".into(),
                law: track,
                limit: None,
            },
        ],
        goals: searchtrack_task().goals,
        references: vec![
            Reference {
                resource: reference(
                    "centre",
                    SignalType::Heading {
                        frame: HeadingFrame::ImagePlane,
                    },
                ),
                value: Some(vec![0.0, 0.0]),
                search: None,
            },
            Reference {
                resource: reference("glance", SignalType::configuration("pan_tilt", 2)),
                value: None,
                search: Some(Search {
                    remember: name(&format!("{node}/head.joints")),
                    lower: vec![-0.9, 0.6],
                    upper: vec![0.9, 1.3],
                    spread: 0.1,
                    recall: 0.8,
                    memory: Vec::new(),
                }),
            },
        ],
        convergence: Default::default(),
        table: Table::new(2),
        placement: None,
        provenance: blank_provenance(node),
    })
}

fn blank_provenance(robot: &str) -> Provenance {
    Provenance {
        robot: robot.into(),
        seed: 0,
        episodes: 0,
        config: LearnConfig::default(),
        transferred_from: None,
    }
}

/// The REACHGRAB task: the grasp converged, a little cost per action.
pub fn reachgrab_task() -> Task {
    Task {
        goals: vec![pattern("**1")],
        goal_reward: 1.0,
        step_reward: -0.1,
        max_actions: 8,
    }
}

/// REACHGRAB, not yet learned, on Dexter's right arm and hand, using the stored schema
/// `searchtrack`. Its state is `(p_searchtrack, p_reach, p_grab)`, as in the paper's Fig. 6.
/// Its actions are assembled: every legal Hooke's-law primitive over the chosen resources (reach
/// `hooke(right_hand.position, stereo.red, right_arm)` and grab
/// `hooke(right_hand.contact, grip, right_hand)`), their subject-to compositions up to `depth`,
/// and `searchtrack` as a temporally extended action. The grip reference is 1 N on each finger.
pub fn reachgrab_schema(depth: usize) -> Result<Schema, BindError> {
    let model = Model::dexter();
    let node = model.name();
    let sim = Sim::new(&model, model.default_world(), SimConfig::default())?;
    let all = sim.resources();
    let mut own = ResourceSet::new();
    for n in [
        "right_hand.position",
        "stereo.red",
        "right_arm",
        "right_hand.contact",
        "right_hand",
    ] {
        let r = all.get(&name(n)).ok_or_else(|| BindError::Missing {
            schema: "reachgrab".into(),
            name: n.to_string(),
            robot: node.to_string(),
        })?;
        own.add(r.clone())?;
    }
    for (s, e) in [
        ("right_hand.position", "right_arm"),
        ("right_hand.contact", "right_hand"),
    ] {
        own.declare_jacobian(&name(s), &name(e))?;
    }
    let mut chosen = contract::qualify(&own, node)?;
    let grip = Resource::new(
        name(&format!("{node}/grip")),
        Role::Reference,
        SignalType::Contact { points: 3 },
    );
    chosen.add(grip.clone())?;
    let primitives = chosen.legal_controllers(&[PotentialKind::Hooke]);
    let named: Vec<(String, ControllerSpec)> = primitives
        .iter()
        .map(|c| {
            let n = if c.effector.as_str().ends_with("arm") {
                "reach"
            } else {
                "grab"
            };
            (n.to_string(), c.clone())
        })
        .collect();
    let mut actions = vec![Action::Schema {
        name: "searchtrack".into(),
    }];
    actions.extend(
        assembler::compositions(&named, depth, &chosen)
            .into_iter()
            .map(|(name, law)| Action::Law {
                name,
                law: learning_law(law),
                limit: None,
            }),
    );
    let mut state = vec![Element::Schema {
        name: "searchtrack".into(),
    }];
    state.extend(named.iter().map(|(_, c)| Element::Controller {
        controller: c.clone(),
    }));
    Ok(Schema {
        version: SCHEMA_VERSION,
        name: "reachgrab".into(),
        convergence: Default::default(),
        table: Table::new(actions.len()),
        state,
        actions,
        goals: reachgrab_task().goals,
        references: vec![Reference {
            resource: grip,
            value: Some(vec![1.0; 3]),
            search: None,
        }],
        placement: None,
        provenance: blank_provenance(node),
    })
}
