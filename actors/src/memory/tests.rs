//! The schema store: round trips, atomic saves, unreadable files kept, transfers.

use super::*;
use cb_services::learn::{End, Learner};
use cb_services::{PotentialKind, Resource, Role, SignalType, State};

fn name(s: &str) -> ResourceName {
    ResourceName::new(s).unwrap()
}

fn reach(arm: &str) -> ControllerSpec {
    ControllerSpec {
        potential: PotentialKind::Hooke,
        feedback: name(&format!("r/{arm}_hand.position")),
        reference: Some(name("r/stereo.red")),
        effector: name(&format!("r/{arm}_arm")),
    }
}

fn schema(n: &str) -> Schema {
    let mut learner = Learner::new(2, LearnConfig::default(), 3).unwrap();
    let s = State::try_from("0".to_string()).unwrap();
    learner.begin(&s, &[]).unwrap();
    learner
        .observe(
            1.0,
            &State::try_from("1".to_string()).unwrap(),
            End::Terminated,
            &[],
        )
        .unwrap();
    Schema {
        version: SCHEMA_VERSION,
        name: n.to_string(),
        state: vec![Element::Controller {
            controller: reach("right"),
        }],
        actions: vec![
            Action::Law {
                name: "reach".into(),
                law: ControlLaw::prioritized([reach("right")]),
                limit: None,
            },
            Action::Schema {
                name: "searchtrack".into(),
            },
        ],
        goals: vec!["1".parse().unwrap()],
        references: Vec::new(),
        convergence: Default::default(),
        table: learner.into_table(),
        placement: None,
        provenance: Provenance {
            robot: "dexter".into(),
            seed: 3,
            episodes: 1,
            config: LearnConfig::default(),
            transferred_from: None,
        },
    }
}

fn temp_store(tag: &str) -> SchemaStore {
    let dir = std::env::temp_dir().join(format!("cb-memory-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    SchemaStore::open(dir).unwrap()
}

#[test]
fn schemas_round_trip_through_the_store() {
    let store = temp_store("round");
    let s = schema("reachgrab");
    let path = store.save(&s).unwrap();
    assert!(path.ends_with("reachgrab.schema.json"));
    assert_eq!(store.load("reachgrab").unwrap(), s);
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(
        text.contains("\"version\": 2") && text.contains("\"robot\": \"dexter\""),
        "human-readable"
    );
    let listed = store.list().unwrap();
    assert_eq!(listed.len(), 1);
    assert_eq!(listed[0].name, "reachgrab");
    store.remove("reachgrab").unwrap();
    assert!(matches!(
        store.load("reachgrab"),
        Err(MemoryError::Missing(_))
    ));
    assert!(matches!(
        store.remove("reachgrab"),
        Err(MemoryError::Missing(_))
    ));
    assert!(matches!(store.load("../etc"), Err(MemoryError::Name(_))));
}

#[test]
fn a_save_that_fails_half_way_leaves_the_old_schema() {
    let store = temp_store("crash");
    let old = schema("s");
    store.save(&old).unwrap();
    let mut new = schema("s");
    new.provenance.episodes = 99;
    let err = store
        .save_with(&new, |file, bytes| {
            file.write_all(&bytes[..bytes.len() / 2])?;
            Err(std::io::Error::other("disk unplugged"))
        })
        .unwrap_err();
    assert!(err.to_string().contains("disk unplugged"), "{err}");
    assert_eq!(store.load("s").unwrap(), old);
    // A temporary left by a process killed mid-save is not a schema.
    std::fs::write(
        store.dir().join(".s.schema.json.tmp.1.1"),
        "{\"version\": 1, \"na",
    )
    .unwrap();
    let listed = store.list().unwrap();
    assert_eq!(listed.len(), 1);
    assert_eq!(listed[0].schema.as_ref().unwrap(), &old);
}

/// Issue 17: temporaries of saves killed half-way are removed when the store opens, once an
/// hour old; a fresh one (a save in progress elsewhere) and other hidden files stay.
#[test]
fn abandoned_temporaries_are_removed_when_the_store_opens() {
    let store = temp_store("abandoned");
    store.save(&schema("s")).unwrap();
    let file = |name: &str, age: u64| {
        let path = store.dir().join(name);
        let f = std::fs::File::create(&path).unwrap();
        let when = std::time::SystemTime::now() - std::time::Duration::from_secs(age);
        f.set_modified(when).unwrap();
        path
    };
    let old = file(".s.schema.json.tmp.1.1", 2 * 3600);
    let fresh = file(".s.schema.json.tmp.2.1", 1);
    let other = file(".keep", 2 * 3600);
    let again = SchemaStore::open(store.dir()).unwrap();
    assert!(!old.exists(), "an abandoned temporary is removed");
    assert!(fresh.exists() && other.exists(), "the rest stays");
    assert_eq!(again.load("s").unwrap(), schema("s"));
}

#[test]
fn unreadable_files_are_listed_with_the_reason_and_kept() {
    let store = temp_store("corrupt");
    store.save(&schema("good")).unwrap();
    let bad = store.dir().join("bad.schema.json");
    std::fs::write(&bad, "{ not json").unwrap();
    let mut future = serde_json::to_value(schema("future")).unwrap();
    future["version"] = 3.into();
    std::fs::write(store.dir().join("future.schema.json"), future.to_string()).unwrap();
    let mut wrong = serde_json::to_value(schema("wrong")).unwrap();
    wrong["table"]["actions"] = 5.into();
    std::fs::write(store.dir().join("wrong.schema.json"), wrong.to_string()).unwrap();
    // Issue 14's defect: a schema of no actions passed the check, then `cb schema show`
    // and `run` panicked on it.
    let mut empty = serde_json::to_value(schema("empty")).unwrap();
    empty["actions"] = serde_json::json!([]);
    empty["table"] = serde_json::to_value(Table::new(0)).unwrap();
    std::fs::write(store.dir().join("empty.schema.json"), empty.to_string()).unwrap();
    let listed = store.list().unwrap();
    let names: Vec<&str> = listed.iter().map(|l| l.name.as_str()).collect();
    assert_eq!(names, ["bad", "empty", "future", "good", "wrong"]);
    let empty = listed[1].schema.as_ref().unwrap_err().to_string();
    assert!(empty.contains("it defines no action"), "{empty}");
    let listed: Vec<_> = listed.into_iter().filter(|l| l.name != "empty").collect();
    let err = |i: usize| listed[i].schema.as_ref().unwrap_err().to_string();
    assert!(err(0).contains("not a schema"), "{}", err(0));
    assert!(err(1).contains("version 3"), "{}", err(1));
    assert!(listed[2].schema.is_ok());
    assert!(err(3).contains("5 actions but it defines 2"), "{}", err(3));
    assert!(bad.exists(), "an unreadable file is never touched");
}

#[test]
fn transfer_renames_resources_and_refuses_what_does_not_fit() {
    let mut s = schema("rg");
    s.placement = Some(crate::spec::PlacementSpec {
        x: [0.4, 0.6],
        y: [-0.2, 0.2],
        z: 0.74,
    });
    let mut set = ResourceSet::new();
    set.add(Resource::new(
        name("r/left_hand.position"),
        Role::Feedback,
        SignalType::Position,
    ))
    .unwrap();
    set.add(Resource::new(
        name("r/stereo.red"),
        Role::Reference,
        SignalType::Position,
    ))
    .unwrap();
    set.add(Resource::new(
        name("r/left_arm"),
        Role::Effector,
        SignalType::configuration("left", 7),
    ))
    .unwrap();
    set.add(Resource::new(
        name("r/head"),
        Role::Effector,
        SignalType::configuration("head", 2),
    ))
    .unwrap();
    set.declare_jacobian(&name("r/left_hand.position"), &name("r/left_arm"))
        .unwrap();
    let map: BTreeMap<_, _> = [
        (name("r/right_hand.position"), name("r/left_hand.position")),
        (name("r/right_arm"), name("r/left_arm")),
    ]
    .into();
    let left = s.transfer("rg_left", &map, &set).unwrap();
    let Element::Controller { controller } = &left.state[0] else {
        panic!("a controller")
    };
    assert_eq!(controller.effector.as_str(), "r/left_arm");
    assert_eq!(left.table, s.table, "the learned values go along");
    assert_eq!(left.provenance.transferred_from.as_deref(), Some("rg"));
    assert_eq!(
        left.placement, None,
        "a placement is in the old robot's world"
    );
    let bad: BTreeMap<_, _> = [
        (name("r/right_hand.position"), name("r/left_hand.position")),
        (name("r/right_arm"), name("r/head")),
    ]
    .into();
    let err = s.transfer("rg_head", &bad, &set).unwrap_err().to_string();
    assert!(
        err.contains("does not fit") && err.contains("r/head"),
        "{err}"
    );
}

#[test]
fn a_tree_transfers_whole_or_not_at_all() {
    let store = temp_store("tree");
    // `sub` is a reach on the right arm; `top` uses it.
    let mut sub = schema("sub");
    sub.actions.truncate(1);
    sub.table = Table::new(1);
    store.save(&sub).unwrap();
    let mut top = schema("top");
    top.state.push(Element::Schema { name: "sub".into() });
    top.actions = vec![Action::Schema { name: "sub".into() }];
    top.table = Table::new(1);
    store.save(&top).unwrap();
    let mut set = ResourceSet::new();
    for (n, role, ty) in [
        ("r/left_hand.position", Role::Feedback, SignalType::Position),
        ("r/stereo.red", Role::Reference, SignalType::Position),
        (
            "r/left_arm",
            Role::Effector,
            SignalType::configuration("left", 7),
        ),
        (
            "r/head",
            Role::Effector,
            SignalType::configuration("head", 2),
        ),
    ] {
        set.add(Resource::new(name(n), role, ty)).unwrap();
    }
    set.declare_jacobian(&name("r/left_hand.position"), &name("r/left_arm"))
        .unwrap();
    let bad: BTreeMap<_, _> = [
        (name("r/right_hand.position"), name("r/left_hand.position")),
        (name("r/right_arm"), name("r/head")),
    ]
    .into();
    assert!(store.transfer_tree("top", "left", &bad, &set).is_err());
    let names = |s: &SchemaStore| -> Vec<String> {
        s.list().unwrap().into_iter().map(|l| l.name).collect()
    };
    assert_eq!(names(&store), ["sub", "top"], "nothing stored");
    let good: BTreeMap<_, _> = [
        (name("r/right_hand.position"), name("r/left_hand.position")),
        (name("r/right_arm"), name("r/left_arm")),
    ]
    .into();
    let saved = store.transfer_tree("top", "left", &good, &set).unwrap();
    assert_eq!(names(&store), ["left", "left.sub", "sub", "top"]);
    let left = store.load("left").unwrap();
    assert_eq!(left.uses(), ["left.sub"]);
    assert_eq!(saved.len(), 2);
}

#[test]
fn the_bindings_of_a_tree_are_its_own_and_those_of_every_schema_it_uses() {
    let store = temp_store("bindings");
    let mut sub = schema("sub");
    sub.state = vec![Element::Controller {
        controller: reach("left"),
    }];
    sub.actions = vec![Action::Law {
        name: "reach".into(),
        law: ControlLaw::prioritized([reach("left")]),
        limit: None,
    }];
    sub.table = Table::new(1);
    store.save(&sub).unwrap();
    let mut top = schema("top");
    top.actions[1] = Action::Schema { name: "sub".into() };
    let names: Vec<String> = store
        .bindings_of_tree(&top)
        .unwrap()
        .iter()
        .map(|n| n.to_string())
        .collect();
    assert_eq!(
        names,
        [
            "r/left_arm",
            "r/left_hand.position",
            "r/right_arm",
            "r/right_hand.position",
            "r/stereo.red"
        ]
    );
    top.actions[1] = Action::Schema {
        name: "gone".into(),
    };
    assert!(matches!(
        store.bindings_of_tree(&top),
        Err(MemoryError::Needed(n)) if n == "gone"
    ));
}

#[test]
fn a_schema_keeps_its_convergence_thresholds_and_refuses_bad_ones() {
    let store = temp_store("convergence");
    let mut s = schema("c");
    let text = serde_json::to_string(&s).unwrap();
    assert!(
        !text.contains("convergence"),
        "the default thresholds are not written: older files and readers agree"
    );
    s.convergence.probability = 0.25;
    store.save(&s).unwrap();
    assert_eq!(store.load("c").unwrap().convergence.probability, 0.25);
    s.convergence.probability = 1.5;
    assert!(matches!(s.check(), Err(SchemaError::Convergence(_))));
    assert!(store.save(&s).is_err(), "a bad schema is not stored");
    assert_eq!(
        store.load("c").unwrap().convergence.probability,
        0.25,
        "the stored one is kept"
    );
}
