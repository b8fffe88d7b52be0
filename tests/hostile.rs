//! Hostile input at every decoder that takes it from outside (issue 17, item 3): the wire
//! envelope, requests and replies, each contract's state, robot frames as JSON and packed, law
//! text and law JSON, schema files in a store, schema specs, resource maps and URDFs. Each takes
//! valid documents mutated (bytes replaced, cut, inserted), random bytes, and random JSON built
//! from the protocol's own field names, and must answer with an error or a value, never panic
//! and never hang; a store with bad files lists each with its reason and leaves it as it was.
//!
//! Bounded and repeatable: a fixed proptest seed and a fixed number of cases per decoder (the
//! million-message run against a live node is a bench program, not this test).

use std::collections::BTreeMap;

use cb_actors::contract::{Command, EffectorStatus, LawStatus, RobotInfo, SensorState, SetLaw};
use cb_actors::manager::ManagerState;
use cb_actors::memory::{Schema, SchemaStore};
use cb_actors::packing::FramePacking;
use cb_actors::spec::SchemaSpec;
use cb_actors::{RobotFrame, syntax};
use cb_runtime::node::{Message, pack_frame, unpack_frame};
use cb_runtime::wire::{self, ErrorCode};
use cb_services::{ControlLaw, ResourceName, RobotModel};
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngSeed};
use serde_json::{Value, json};

fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0xC0B),
        failure_persistence: None,
        ..Config::default()
    }
}

/// `seed` with bytes replaced, cut short, with bytes inserted, or random bytes instead.
fn mutated(seed: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    let (a, b, c) = (seed.clone(), seed.clone(), seed);
    prop_oneof![
        prop::collection::vec((any::<Index>(), any::<u8>()), 1..8).prop_map(move |edits| {
            let mut bytes = a.clone();
            for (at, byte) in edits {
                let i = at.index(bytes.len());
                bytes[i] = byte;
            }
            bytes
        }),
        any::<Index>().prop_map(move |at| b[..at.index(b.len() + 1)].to_vec()),
        (any::<Index>(), prop::collection::vec(any::<u8>(), 1..32)).prop_map(
            move |(at, inserted)| {
                let mut bytes = c.clone();
                let i = at.index(bytes.len() + 1);
                bytes.splice(i..i, inserted);
                bytes
            }
        ),
        prop::collection::vec(any::<u8>(), 0..256),
    ]
}

/// Random JSON whose keys are the protocol's own field names, so decoders get past their first
/// check: numbers huge, negative, fractional; strings of names and nonsense; nesting to depth 4.
fn json_value() -> impl Strategy<Value = Value> {
    const KEYS: &[&str] = &[
        "v",
        "op",
        "state",
        "patch",
        "seq",
        "ok",
        "error",
        "code",
        "message",
        "type",
        "kind",
        "chain",
        "dof",
        "value",
        "time",
        "maps",
        "jacobians",
        "effector",
        "jacobian",
        "rows",
        "cols",
        "data",
        "position",
        "ranges",
        "lower",
        "upper",
        "target",
        "holding",
        "watchdog",
        "sensors",
        "effectors",
        "command",
        "law",
        "controllers",
        "controller",
        "potential",
        "feedback",
        "reference",
        "priority",
        "name",
        "format",
        "version",
        "table",
        "goals",
    ];
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(|v| json!(v)),
        prop_oneof![any::<f64>(), -1e3..1e3f64]
            .prop_filter("JSON numbers are finite", |v| v.is_finite())
            .prop_map(|v| json!(v)),
        prop_oneof![
            prop::sample::select(KEYS).prop_map(str::to_string),
            "[a-z_.]{0,12}",
            "\\PC{0,8}"
        ]
        .prop_map(Value::String),
    ];
    leaf.prop_recursive(4, 48, 6, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
            prop::collection::vec((prop::sample::select(KEYS), inner), 0..6).prop_map(|pairs| {
                Value::Object(pairs.into_iter().map(|(k, v)| (k.to_string(), v)).collect())
            }),
        ]
    })
}

/// Bytes: mutations of any of `seeds`, or random protocol-shaped JSON.
fn hostile(seeds: Vec<Vec<u8>>) -> impl Strategy<Value = Vec<u8>> {
    let mutations: Vec<_> = seeds.into_iter().map(mutated).collect();
    prop_oneof![
        prop::strategy::Union::new(mutations),
        json_value().prop_map(|v| serde_json::to_vec(&v).unwrap()),
    ]
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

const SENSOR: &str = r#"{"type": {"kind": "position"}, "value": [0.1, 0.2, 0.3], "time": 1.5,
  "maps": ["right_arm"], "jacobians": [{"effector": "right_arm",
  "jacobian": {"rows": 3, "cols": 2, "data": [1, 0, 0, 1, 0, 0]}}]}"#;
const EFFECTOR: &str = r#"{"type": {"kind": "configuration", "chain": "pan_tilt", "dof": 2},
  "position": [0.1, -0.2], "ranges": [{"lower": -1.0, "upper": 1.0}, {"lower": null, "upper": null}],
  "target": [0.0, 0.0], "holding": false, "watchdog": 0.5, "time": 1.5}"#;

fn frame_state() -> String {
    format!(
        r#"{{"time": 1.5, "sensors": {{"tip": {SENSOR}}}, "effectors": {{"right_arm": {EFFECTOR}}}}}"#
    )
}

fn seeds(documents: &[&str]) -> Vec<Vec<u8>> {
    documents.iter().map(|d| d.as_bytes().to_vec()).collect()
}

proptest! {
    #![proptest_config(config(512))]

    /// Requests and replies: refused with a documented code, or decoded.
    #[test]
    fn the_wire_decoders_refuse_with_a_code(bytes in hostile(seeds(&[
        r#"{"v": 1, "op": "get"}"#,
        r#"{"v": 1, "op": "update", "patch": {"command": [0.1, 0.2]}}"#,
        r#"{"v": 1, "op": "replace", "state": {"law": "hooke(a/b, a/c, a/d)"}}"#,
        r#"{"v": 1, "ok": {"x": 1}}"#,
        r#"{"v": 1, "error": {"code": "invalid_state", "message": "no"}}"#,
    ]))) {
        if let Err(e) = wire::decode_request(&bytes) {
            let code: ErrorCode = e.code();
            prop_assert!(!e.to_string().is_empty(), "{code:?}");
        }
        let _ = wire::decode_reply(&bytes);
        let _ = wire::decode_value(&bytes);
        let _ = wire::decode_envelope::<Value>(&bytes);
    }

    /// Each contract's state as a client or a service may send it.
    #[test]
    fn contract_states_decode_or_are_refused(bytes in hostile(seeds(&[
        SENSOR, EFFECTOR, &frame_state(), r#"{"command": [0.1, 0.2]}"#,
        r#"{"law": "hooke(a/b, a/c, a/d) <| joint_centring(a/e, a/d)"}"#,
    ]))) {
        let _ = serde_json::from_slice::<SensorState>(&bytes);
        let _ = serde_json::from_slice::<EffectorStatus>(&bytes);
        let _ = serde_json::from_slice::<Command>(&bytes);
        let _ = serde_json::from_slice::<SetLaw>(&bytes);
        let _ = serde_json::from_slice::<LawStatus>(&bytes);
        let _ = serde_json::from_slice::<ManagerState>(&bytes);
        let _ = serde_json::from_slice::<RobotInfo>(&bytes);
    }

    /// A robot frame from elsewhere, as JSON (checked into its typed form) and packed.
    #[test]
    fn robot_frames_decode_or_are_refused(bytes in hostile(vec![
        wire::encode_envelope(7, &serde_json::from_str::<Value>(&frame_state()).unwrap()),
        packed_frame(),
    ])) {
        if let Ok((_, state)) = wire::decode_envelope::<<RobotFrame as Message>::Wire>(&bytes) {
            let _ = RobotFrame::from_wire(state);
        }
        let _ = unpack_frame::<RobotFrame>(&bytes, &mut FramePacking::default());
    }

    /// Law text and law JSON, as `cb run` and the law manager take them.
    #[test]
    fn laws_parse_or_are_refused(bytes in hostile(seeds(&[
        "hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm) <| joint_centring(dexter/right_arm.joints, dexter/right_arm)",
        r#"{"controllers": [{"controller": {"potential": "hooke", "feedback": "a/b", "reference": "a/c", "effector": "a/d"}}]}"#,
    ]))) {
        let _ = syntax::parse(&text(&bytes));
        let _ = serde_json::from_slice::<ControlLaw>(&bytes);
    }

    /// Resource maps of a transfer (`--map FROM=TO`).
    #[test]
    fn resource_maps_are_read_or_refused(pairs in prop::collection::vec(
        hostile(seeds(&["dexter/*=ubot5/*", "dexter/right_arm=dexter/left_arm", "a=b"])), 1..4)) {
        let pairs: Vec<String> = pairs.iter().map(|p| text(p)).collect();
        let bindings = [ResourceName::new("dexter/right_arm").unwrap()];
        let _ = cb_actors::maps::resource_map(&pairs, &bindings);
    }
}

fn packed_frame() -> Vec<u8> {
    let state = serde_json::from_str(&frame_state()).unwrap();
    let frame = RobotFrame::from_wire(state).expect("the seed frame is valid");
    let mut bytes = Vec::new();
    pack_frame(7, &frame, &mut FramePacking::default(), &mut bytes);
    bytes
}

fn read(path: &str) -> String {
    std::fs::read_to_string(format!("{}/{path}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

proptest! {
    #![proptest_config(config(96))]

    /// Schema specs, as `cb learn --spec` and the learner read them (TOML or JSON).
    #[test]
    fn schema_specs_are_read_or_refused(bytes in hostile(vec![
        read("specs/reachgrab.toml").into_bytes(),
        read("specs/searchtrack.toml").into_bytes(),
    ])) {
        let _ = SchemaSpec::from_toml(&text(&bytes));
        let _ = SchemaSpec::from_json(&text(&bytes));
    }

    /// URDFs, as `cb robot inspect` and the robot models read them.
    #[test]
    fn urdfs_are_read_or_refused(bytes in hostile(vec![
        read("models/mixed.urdf").into_bytes(),
        read("models/elbow.urdf").into_bytes(),
    ])) {
        if let Ok(model) = RobotModel::from_urdf_str(&text(&bytes)) {
            for leaf in model.leaves() {
                let _ = model.chain(leaf);
            }
        }
    }

    /// Schema files in a store: each bad one listed with its reason, none touched, the good one
    /// still read.
    #[test]
    fn a_store_lists_bad_schema_files_with_reasons_and_leaves_them(
        files in prop::collection::vec(hostile(vec![schema_file()]), 1..4)
    ) {
        let dir = tempdir();
        let store = SchemaStore::open(&dir).unwrap();
        let good = store.save(&schema()).unwrap();
        let mut written = BTreeMap::new();
        for (i, bytes) in files.iter().enumerate() {
            let path = dir.join(format!("bad{i}.schema.json"));
            std::fs::write(&path, bytes).unwrap();
            written.insert(format!("bad{i}"), (path, bytes.clone()));
        }
        let listed = store.list().unwrap();
        prop_assert_eq!(listed.len(), files.len() + 1);
        for entry in &listed {
            if let Err(e) = &entry.schema {
                prop_assert!(!e.to_string().is_empty());
            }
        }
        for (path, bytes) in written.values() {
            prop_assert_eq!(&std::fs::read(path).unwrap(), bytes, "untouched");
        }
        prop_assert!(listed.iter().any(|l| l.path == good && l.schema.is_ok()));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

fn schema() -> Schema {
    cb_sim::tasks::searchtrack_schema(&cb_sim::Model::dexter(), "left_camera")
        .expect("the paper's SEARCHTRACK binds")
}

fn schema_file() -> Vec<u8> {
    let dir = tempdir();
    let path = SchemaStore::open(&dir).unwrap().save(&schema()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    bytes
}

/// A fresh directory of this process's own.
fn tempdir() -> std::path::PathBuf {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "cb-hostile-{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
