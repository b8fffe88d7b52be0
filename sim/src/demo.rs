//! The paper's workflow end to end, as `cb demo` shows it: simulated Dexter learns SEARCHTRACK
//! and then REACHGRAB (which uses the stored SEARCHTRACK as one of its actions) over many seeds,
//! each stored and judged on fresh episodes; both are transferred without retraining by
//! type-checked substitution (SEARCHTRACK to Dexter's other camera, REACHGRAB to Dexter's left
//! arm, to uBot-5 and to pedestal6, a robot of a user's own from `examples/robots/`), and the
//! transfers are run; the transfer onto desk5 (a fixed camera, a two-jaw gripper) and an
//! ill-typed substitution are refused. Last, uBot-5 drives round a box to a ball beyond its
//! reach and reaches it, by control laws ([`drive::fetch`]).
//!
//! Every stored schema is judged, and every transfer run, on episodes as actor trees (the robot
//! served on a node, each episode a supervisor tree; `cb_sim::tasks`). The learning runs are on
//! the direct path unless [`DemoConfig::learn_as_actors`]: the same episodes bit for bit (tests
//! and the `episodes` bench check it), about three times faster, with the seeds' runs spread
//! over the cores ([`learning::workers`]; the same learning bit for bit), which keeps the demo to
//! a minute or two.
//!
//! [`run`] does it all and tells the caller of each step as an [`Event`] (the caller prints,
//! draws progress and writes figures); it returns the one-line [`Report`]s of the summary.

use cb_actors::maps::{self, MapError};
use cb_actors::memory::{MemoryError, SchemaStore};
use cb_actors::spec::SchemaSpec;

use crate::learning::{self, EvalError, Learned, LearningError, Progress, summary};
use crate::model::Model;
use crate::specs::{self, SpecBindError};
use crate::tasks::drive::{self, Fetch, FetchError};

/// How many runs, from which seed, and how many fresh episodes judge each stored schema.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DemoConfig {
    /// Training runs of each schema (seeds `first_seed..first_seed + seeds`).
    pub seeds: u64,
    pub first_seed: u64,
    /// Fresh episodes each stored and each transferred schema is run on, as actor trees.
    pub trials: u64,
    /// Learning episodes as actor trees too (else on the direct path).
    pub learn_as_actors: bool,
}

impl Default for DemoConfig {
    fn default() -> Self {
        Self {
            seeds: 20,
            first_seed: 0,
            trials: 20,
            learn_as_actors: false,
        }
    }
}

/// A stored schema's greedy policy run on fresh episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct Trial {
    pub name: String,
    /// The fraction of episodes that reached a goal.
    pub rate: f64,
    /// For a schema that reaches, the successes within the arm's reach and beyond it.
    pub split: Option<learning::Split>,
    pub episodes: u64,
    /// Whether the episodes ran as actor trees.
    pub actors: bool,
}

/// What the demo is doing, as it goes.
#[derive(Debug)]
pub enum Event<'a> {
    /// A numbered step begins.
    Step { number: usize, title: &'a str },
    /// A spec's learning begins.
    Learning(&'a SchemaSpec),
    /// The learning of the spec in progress goes on.
    Progress(Progress<'a>),
    /// A spec learned over its seeds; its first seed's schema is stored.
    Learned(&'a Learned),
    /// A stored schema was run on fresh episodes.
    Trial(&'a Trial),
    /// A schema tree was transferred onto `robot`, saved as `saved` (the top schema first).
    Transferred {
        from: &'a str,
        saved: &'a [String],
        robot: &'a str,
    },
    /// The type check refused a transfer.
    Refused {
        from: &'a str,
        to: &'a str,
        error: &'a MemoryError,
    },
    /// uBot-5 drove to a ball beyond its reach and reached it.
    Fetched(&'a Fetch),
}

/// One line of the demo's summary.
#[derive(Clone, Debug, PartialEq)]
pub struct Report(pub String);

/// Why the demo stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DemoError {
    #[error(transparent)]
    Learning(#[from] LearningError),
    #[error(transparent)]
    Eval(#[from] EvalError),
    #[error(transparent)]
    Memory(#[from] MemoryError),
    #[error(transparent)]
    Map(#[from] MapError),
    #[error(transparent)]
    Robot(#[from] SpecBindError),
    #[error(transparent)]
    Fetch(#[from] FetchError),
    #[error(
        "the head's saccade was accepted on an arm: the type check let an ill-typed transfer through"
    )]
    IllTypedAccepted,
}

/// The seeds of the fresh episodes that judge a stored schema: apart from the training and
/// the evaluation seeds.
fn trial_seeds(n: u64) -> Vec<u64> {
    (0..n).map(|k| 3_000_000 + k).collect()
}

/// The transfers: from, to, onto which robot, and the substitutions. The last two are onto
/// robots of a user's own ([`own_robots`]): the first fits, the second (a fixed camera, a
/// two-jaw gripper) is refused by the type check.
const TRANSFERS: [(&str, &str, &str, &[&str]); 5] = [
    (
        "searchtrack",
        "searchtrack_right",
        "dexter",
        &["dexter/left_camera.red=dexter/right_camera.red"],
    ),
    (
        "reachgrab",
        "reachgrab_left",
        "dexter",
        &[
            "dexter/right_hand.position=dexter/left_hand.position",
            "dexter/right_arm=dexter/left_arm",
            "dexter/right_hand.contact=dexter/left_hand.contact",
            "dexter/right_hand=dexter/left_hand",
        ],
    ),
    (
        "reachgrab",
        "reachgrab_ubot5",
        "ubot5",
        &[
            "dexter/*=ubot5/*",
            "ubot5/left_camera.red=ubot5/camera.red",
            "ubot5/stereo.red=ubot5/depth.red",
        ],
    ),
    (
        "reachgrab",
        "reachgrab_pedestal6",
        "pedestal6",
        &[
            "dexter/*=pedestal6/*",
            "pedestal6/left_camera.red=pedestal6/camera.red",
            "pedestal6/stereo.red=pedestal6/depth.red",
            "pedestal6/right_hand.position=pedestal6/hand.position",
            "pedestal6/right_arm=pedestal6/arm",
            "pedestal6/right_hand.contact=pedestal6/hand.contact",
            "pedestal6/right_hand=pedestal6/hand",
        ],
    ),
    (
        "reachgrab",
        "reachgrab_desk5",
        "desk5",
        &[
            "dexter/*=desk5/*",
            "desk5/left_camera.red=desk5/camera.red",
            "desk5/stereo.red=desk5/depth.red",
            "desk5/right_hand.position=desk5/gripper.position",
            "desk5/right_arm=desk5/arm",
            "desk5/right_hand.contact=desk5/gripper.contact",
            "desk5/right_hand=desk5/gripper",
        ],
    ),
];

/// The two robots of a user's own in `examples/robots/` (a URDF and a robot description file
/// each), compiled in: pedestal6 (a 6-DOF arm, a three-finger hand, a pan/tilt RGB-D camera) and
/// desk5 (a 5-DOF arm, a two-jaw gripper, a fixed camera).
pub fn own_robots() -> Vec<Model> {
    [
        (
            include_str!("../../examples/robots/pedestal6.robot.toml"),
            include_str!("../../examples/robots/pedestal6.urdf"),
        ),
        (
            include_str!("../../examples/robots/desk5.robot.toml"),
            include_str!("../../examples/robots/desk5.urdf"),
        ),
    ]
    .into_iter()
    .map(|(text, urdf)| {
        crate::model::description::parse(text, urdf)
            .expect("the example robots read (a test checks)")
    })
    .collect()
}

/// ` (… within reach, … beyond)` for a trial of a schema that reaches.
fn split_text(t: &Trial) -> String {
    t.split.map_or(String::new(), |s| format!(" ({s})"))
}

/// Runs the demo (see the module documentation) with its schemas in `store`, telling `event`
/// of each step.
pub fn run(
    store: &SchemaStore,
    config: DemoConfig,
    mut event: impl FnMut(Event<'_>) + Send,
) -> Result<Vec<Report>, DemoError> {
    let mut reports = Vec::new();
    let own = own_robots();
    let lookup = |name: &str| store.load_used(name);
    let trial = |name: &str, episodes: u64, event: &mut dyn FnMut(Event<'_>)| {
        let schema = store.load(name)?;
        let seeds = trial_seeds(episodes);
        let outcomes = learning::evaluate(&schema, &own, &lookup, &seeds, true)?;
        let robot = learning::robot_of(&schema, &own)?;
        let split = crate::tasks::reachable(&robot, &schema, &seeds)
            .map_err(EvalError::from)?
            .map(|reachable| learning::Split::of(&outcomes, &reachable));
        let t = Trial {
            name: name.to_string(),
            rate: learning::rate(&outcomes),
            split,
            episodes,
            actors: true,
        };
        event(Event::Trial(&t));
        Ok::<_, DemoError>(t)
    };
    // A shipped spec learned over `seeds` runs from the first seed, stored, and its schema run
    // on fresh episodes.
    let learn_shipped = |name: &str, seeds: u64, event: &mut (dyn FnMut(Event<'_>) + Send)| {
        let mut spec = specs::shipped(name).expect("a shipped spec");
        spec.learning.seeds = seeds;
        spec.learning.first_seed = config.first_seed;
        event(Event::Learning(&spec));
        let learned = learning::learn(
            &spec,
            &[],
            &lookup,
            config.learn_as_actors,
            learning::workers(),
            |p| {
                event(Event::Progress(p));
                true
            },
        )?;
        store.save(&learned.schema)?;
        event(Event::Learned(&learned));
        let t = trial(name, config.trials, event)?;
        Ok::<_, DemoError>((learned, t))
    };
    let steps = [
        (
            "searchtrack",
            "simulated Dexter learns SEARCHTRACK (search: saccade to where red was seen; track: centre it)",
        ),
        (
            "reachgrab",
            "simulated Dexter learns REACHGRAB: SEARCHTRACK as one action, reach and grab and their subject-to compositions as the others",
        ),
    ];
    for (number, (name, title)) in steps.into_iter().enumerate() {
        event(Event::Step {
            number: number + 1,
            title,
        });
        let (learned, t) = learn_shipped(name, config.seeds, &mut event)?;
        reports.push(Report(format!(
            "{}: {}; greedy success {:.0}%{}",
            name.to_uppercase(),
            summary(&learned.to_optimal),
            t.rate * 100.0,
            split_text(&t)
        )));
    }
    event(Event::Step {
        number: 3,
        title: "transfers (type-checked substitution), run without retraining",
    });
    for (from, to, robot, pairs) in TRANSFERS {
        let schema = store.load(from)?;
        let pairs: Vec<String> = pairs.iter().map(|m| m.to_string()).collect();
        let map = maps::resource_map(&pairs, &store.bindings_of_tree(&schema)?)?;
        let model = specs::robot_named(robot, &own)?;
        let resources = specs::robot_resources(&model, robot)?;
        match store.transfer_tree(from, to, &map, &resources) {
            Ok(saved) => {
                let names: Vec<String> = saved.into_iter().rev().map(|s| s.name).collect();
                event(Event::Transferred {
                    from,
                    saved: &names,
                    robot,
                });
                let t = trial(to, config.trials, &mut event)?;
                reports.push(Report(format!(
                    "{to} (transferred from {from}): greedy success {:.0}%{}",
                    t.rate * 100.0,
                    split_text(&t)
                )));
            }
            Err(error) => {
                event(Event::Refused {
                    from,
                    to,
                    error: &error,
                });
                reports.push(Report(format!("{to}: refused ({error})")));
            }
        }
    }
    event(Event::Step {
        number: 4,
        title: "an ill-typed substitution is refused",
    });
    let schema = store.load("searchtrack")?;
    let map = maps::resource_map(
        &["dexter/head=dexter/right_arm".to_string()],
        &schema.bindings(),
    )?;
    let resources = specs::robot_resources(&Model::dexter(), "dexter")?;
    match store.transfer_tree("searchtrack", "searchtrack_arm", &map, &resources) {
        Ok(_) => return Err(DemoError::IllTypedAccepted),
        Err(error) => event(Event::Refused {
            from: "searchtrack",
            to: "searchtrack_arm",
            error: &error,
        }),
    }
    event(Event::Step {
        number: 5,
        title: "uBot-5 drives round a box to a ball beyond its reach, then reaches it (control laws: the harmonic potential on the floor's grid, the head tracking; then Hooke's law)",
    });
    let f = drive::fetch()?;
    event(Event::Fetched(&f));
    reports.push(Report(format!(
        "uBot-5 fetch: drove {:.1} m in {:.1} s round the obstacles (never nearer than {:.2} m), \
         stopped {:.2} m from the ball, the hand then {:.1} mm from it{}",
        f.path,
        f.seconds,
        f.clearance,
        f.apart,
        f.miss * 1000.0,
        if f.converged { "" } else { " (not converged)" }
    )));
    event(Event::Step {
        number: 6,
        title: "simulated uBot-5 learns FETCH: the drive (as in 5) and a grab as actions, with the transferred REACHGRAB and its SEARCHTRACK; the ball always beyond its reach",
    });
    let (learned, t) = learn_shipped("fetch", config.seeds.min(FETCH_SEEDS), &mut event)?;
    reports.push(Report(format!(
        "FETCH: {}; greedy success {:.0}% (the ball beyond the arm's reach from the start)",
        summary(&learned.to_optimal),
        t.rate * 100.0,
    )));
    Ok(reports)
}

/// FETCH's runs (its episodes are the longest: a drive across the room).
const FETCH_SEEDS: u64 = 10;

#[cfg(test)]
mod tests {
    use super::*;

    /// The whole demo on one seed, every trial an actor tree (learning on the direct path, which
    /// gives the same episodes: FETCH's drives are long): every step reported in order, the
    /// schemas and the four transfers that fit stored, the ill-typed ones refused and not
    /// stored.
    #[test]
    fn the_demo_learns_stores_transfers_and_refuses_the_ill_typed() {
        let dir = std::env::temp_dir().join(format!("cb-demo-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let store = SchemaStore::open(&dir).unwrap();
        let config = DemoConfig {
            seeds: 1,
            first_seed: 0,
            trials: 2,
            learn_as_actors: false,
        };
        let mut seen = Vec::new();
        let reports = run(&store, config, |e| match e {
            Event::Step { number, .. } => seen.push(format!("step {number}")),
            Event::Learning(spec) => seen.push(format!("learn {}", spec.name)),
            Event::Progress(_) => {}
            Event::Learned(l) => seen.push(format!("learned {}", l.schema.name)),
            Event::Trial(t) => seen.push(format!("trial {} {}", t.name, t.actors)),
            Event::Transferred { saved, .. } => seen.push(format!("saved {}", saved.join("+"))),
            Event::Refused { to, .. } => seen.push(format!("refused {to}")),
            Event::Fetched(f) => seen.push(format!("fetched {}", f.converged)),
        })
        .unwrap();
        assert_eq!(
            seen,
            [
                "step 1",
                "learn searchtrack",
                "learned searchtrack",
                "trial searchtrack true",
                "step 2",
                "learn reachgrab",
                "learned reachgrab",
                "trial reachgrab true",
                "step 3",
                "saved searchtrack_right",
                "trial searchtrack_right true",
                "saved reachgrab_left+reachgrab_left.searchtrack",
                "trial reachgrab_left true",
                "saved reachgrab_ubot5+reachgrab_ubot5.searchtrack",
                "trial reachgrab_ubot5 true",
                "saved reachgrab_pedestal6+reachgrab_pedestal6.searchtrack",
                "trial reachgrab_pedestal6 true",
                "refused reachgrab_desk5",
                "step 4",
                "refused searchtrack_arm",
                "step 5",
                "fetched true",
                "step 6",
                "learn fetch",
                "learned fetch",
                "trial fetch true",
            ]
        );
        assert_eq!(reports.len(), 9, "{reports:?}");
        assert!(
            reports[8].0.starts_with("FETCH: episodes until"),
            "{reports:?}"
        );
        assert!(
            reports[7].0.starts_with("uBot-5 fetch: drove"),
            "{reports:?}"
        );
        assert!(
            reports[6].0.starts_with("reachgrab_desk5: refused"),
            "{reports:?}"
        );
        assert!(reports[0].0.starts_with("SEARCHTRACK: episodes until"));
        let stored: Vec<String> = store.list().unwrap().into_iter().map(|l| l.name).collect();
        assert!(
            !stored.contains(&"searchtrack_arm".to_string()),
            "{stored:?}"
        );
        assert!(
            stored.contains(&"reachgrab_ubot5".to_string()),
            "{stored:?}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
