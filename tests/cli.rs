//! The `cb` program run as a user would: output and errors of `cb robot inspect`.

use std::process::{Command, Output};

fn cb(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cb"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cb runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Each `(args, expected)` exits non-zero with `expected` in its error and no panic.
fn assert_each_fails(cases: &[(&[&str], &str)]) {
    for (args, expected) in cases {
        let out = cb(args);
        assert!(!out.status.success(), "{args:?} succeeded");
        let err = stderr(&out);
        assert!(err.contains(expected), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn inspect_prints_joints_pose_and_jacobian() {
    let out = cb(&["robot", "inspect", "models/panda.urdf"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("chain panda_link0 -> panda_hand, 7 moving joints"),
        "{text}"
    );
    assert!(text.contains("panda_joint4"));
    assert!(text.contains("-3.0718"));
    assert!(text.contains("geometric Jacobian (6x7"));
}

#[test]
fn inspect_json_agrees_with_the_library() {
    let q = "0.1,-0.2,0.3,-1.5,0.2,1.6,-0.4";
    let out = cb(&[
        "robot",
        "inspect",
        "models/panda.urdf",
        "--tip",
        "panda_hand",
        "--q",
        q,
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let model =
        cb_services::RobotModel::from_urdf_str(include_str!("../models/panda.urdf")).unwrap();
    let chain = model.chain("panda_hand").unwrap();
    let qv: Vec<f64> = q.split(',').map(|s| s.parse().unwrap()).collect();
    let pose = chain.forward(&qv).unwrap();
    let j = chain.jacobian(&qv).unwrap();
    for i in 0..3 {
        let got = v["pose"]["position"][i].as_f64().unwrap();
        assert!((got - pose.translation.vector[i]).abs() < 1e-12);
    }
    let rows = v["jacobian"].as_array().unwrap();
    assert_eq!(rows.len(), 6);
    for (r, row) in rows.iter().enumerate() {
        for (c, x) in row.as_array().unwrap().iter().enumerate() {
            assert!((x.as_f64().unwrap() - j[(r, c)]).abs() < 1e-12);
        }
    }
    assert_eq!(v["joints"][3]["upper"].as_f64(), Some(-0.0698));
}

#[test]
fn continuous_joints_have_no_limits_in_json() {
    let out = cb(&[
        "robot",
        "inspect",
        "models/mixed.urdf",
        "--tip",
        "tool",
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["joints"][0]["lower"].is_null());
    assert_eq!(v["joints"][0]["kind"], "continuous");
}

#[test]
fn inspect_errors_are_clear_and_exit_non_zero() {
    let cases: &[(&[&str], &str)] = &[
        (
            &["robot", "inspect", "models/nope.urdf"],
            "cannot read `models/nope.urdf`",
        ),
        (&["robot", "inspect", "Cargo.toml"], "invalid URDF"),
        (
            &["robot", "inspect", "models/panda.urdf", "--tip", "paw"],
            "unknown link `paw`",
        ),
        (
            &["robot", "inspect", "models/panda.urdf", "--q", "1,2,3"],
            "the chain has 7 joints, got 3 joint values",
        ),
        (
            &["robot", "inspect", "models/panda.urdf", "--q", "1,x,3"],
            "`x` is not a number",
        ),
        (
            &["robot", "inspect", "models/mixed.urdf"],
            "2 leaf links (tool, camera); choose the tip with --tip",
        ),
    ];
    assert_each_fails(cases);
}

#[test]
fn joint_values_outside_the_limits_warn() {
    let out = cb(&["robot", "inspect", "models/panda.urdf", "--q=0,0,0,0,0,0,0"]);
    assert!(out.status.success());
    assert!(stderr(&out).contains("warning: 0 is outside the range of joint `panda_joint4`"));
}

/// A 40x30 map: a border wall, an inner wall with one gap, an enclosed pocket, and grey unknown.
fn write_map(dir: &std::path::Path, name: &str) -> std::path::PathBuf {
    let mut img = image::GrayImage::from_pixel(40, 30, image::Luma([255]));
    for x in 0..40 {
        for y in 0..30 {
            let border = x == 0 || y == 0 || x == 39 || y == 29;
            let wall = x == 20 && y != 25;
            let pocket = (30..=34).contains(&x)
                && (3..=7).contains(&y)
                && (x == 30 || x == 34 || y == 3 || y == 7);
            if border || wall || pocket {
                img.put_pixel(x, y, image::Luma([0]));
            }
        }
    }
    img.put_pixel(10, 10, image::Luma([128])); // unknown
    let path = dir.join(name);
    img.save(&path).unwrap();
    path
}

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("cb-cli-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn plan_finds_a_path_through_the_gap_and_draws_it() {
    let dir = temp_dir("plan");
    for name in ["map.png", "map.pgm"] {
        let map = write_map(&dir, name);
        let out = dir.join(format!("{name}.plan.png"));
        let result = cb(&[
            "plan",
            "--map",
            map.to_str().unwrap(),
            "--goal",
            "35,5",
            "--start",
            "5,5",
            "--out",
            out.to_str().unwrap(),
            "--json",
        ]);
        assert!(result.status.success(), "{name}: {}", stderr(&result));
        let v: serde_json::Value = serde_json::from_slice(&result.stdout).unwrap();
        assert_eq!(v["usable_gradient"], 1.0);
        let cells = v["path"]["cells"].as_array().unwrap();
        assert_eq!(cells.first().unwrap(), &serde_json::json!([5, 5]));
        assert_eq!(cells.last().unwrap(), &serde_json::json!([35, 5]));
        // The path crosses the inner wall only through its gap, and never touches an obstacle.
        let img = image::open(&map).unwrap().into_luma8();
        for c in cells {
            let (x, y) = (c[0].as_u64().unwrap() as u32, c[1].as_u64().unwrap() as u32);
            assert_eq!(
                img.get_pixel(x, y).0[0],
                255,
                "path cell ({x}, {y}) is not free"
            );
            if x == 20 {
                assert_eq!(y, 25, "crossed the wall outside the gap");
            }
        }
        assert!(
            v["path"]["length"].as_f64().unwrap() > 30.0 + 2.0 * 19.0,
            "the detour through the gap is long"
        );
        let picture = image::open(&out).unwrap();
        assert_eq!((picture.width(), picture.height()), (40, 30));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plan_errors_are_clear_and_exit_non_zero() {
    let dir = temp_dir("plan-errors");
    let map = write_map(&dir, "map.png");
    let m = map.to_str().unwrap();
    let not_image = dir.join("notes.png");
    std::fs::write(&not_image, "this is not a picture").unwrap();
    let cases: &[(&[&str], &str)] = &[
        (
            &["plan", "--map", "nope.pgm", "--goal", "1,1"],
            "cannot read map `nope.pgm`",
        ),
        (
            &[
                "plan",
                "--map",
                not_image.to_str().unwrap(),
                "--goal",
                "1,1",
            ],
            "is not a PGM or PNG image",
        ),
        (
            &["plan", "--map", m, "--goal", "0,0"],
            "goal (0, 0) is inside an obstacle",
        ),
        (
            &["plan", "--map", m, "--goal", "10,10"],
            "goal (10, 10) is inside an obstacle (or unknown space)",
        ),
        (
            &["plan", "--map", m, "--goal", "99,5"],
            "goal (99, 5) is outside the map",
        ),
        (
            &["plan", "--map", m, "--goal", "5,5", "--start", "20,5"],
            "start (20, 5) is inside an obstacle",
        ),
        (
            &["plan", "--map", m, "--goal", "5,5", "--start", "32,5"],
            "no path: start (32, 5) is cut off from the goal",
        ),
        (
            &["plan", "--map", m, "--goal", "five,5"],
            "is not a cell coordinate",
        ),
        (
            &[
                "plan",
                "--map",
                m,
                "--goal",
                "5,5",
                "--free",
                "0.9",
                "--occupied",
                "0.5",
            ],
            "thresholds must satisfy",
        ),
    ];
    assert_each_fails(cases);
    // Unknown space may be declared free.
    let out = cb(&["plan", "--map", m, "--goal", "10,10", "--unknown", "free"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The wall scene of models/, on a coarse grid so the debug build plans it quickly.
fn coarse_scene(dir: &std::path::Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string("models/wall_scene.json")
        .unwrap()
        .replace("\"cell\": 0.02", "\"cell\": 0.05")
        .replace("\"margin\": 0.04", "\"margin\": 0.02");
    let path = dir.join("scene.json");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn plan_in_a_scene_goes_around_the_wall() {
    let dir = temp_dir("scene");
    let scene = coarse_scene(&dir);
    let out = dir.join("slice.png");
    let result = cb(&[
        "plan",
        "--scene",
        scene.to_str().unwrap(),
        "--goal",
        "0.75,0,0.12",
        "--start",
        "0.25,0,0.12",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(result.status.success(), "{}", stderr(&result));
    let v: serde_json::Value = serde_json::from_slice(&result.stdout).unwrap();
    assert_eq!(v["usable_gradient"], 1.0);
    let points = v["path"]["points"].as_array().unwrap();
    for p in points {
        let (x, y, z) = (
            p[0].as_f64().unwrap(),
            p[1].as_f64().unwrap(),
            p[2].as_f64().unwrap(),
        );
        let in_wall = (x - 0.5).abs() <= 0.02 && y.abs() <= 0.35 && z <= 0.5;
        assert!(
            !in_wall && z > 0.0,
            "path point ({x}, {y}, {z}) is inside an obstacle"
        );
    }
    assert!(
        v["path"]["length"].as_f64().unwrap() > 0.6,
        "the path goes around, not through, the wall"
    );
    assert!(image::open(&out).is_ok());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plan_scene_errors_are_clear() {
    let dir = temp_dir("scene-errors");
    let scene = coarse_scene(&dir);
    let s = scene.to_str().unwrap();
    let bad_json = dir.join("bad.json");
    std::fs::write(&bad_json, "{ \"bodies\": [ }").unwrap();
    let no_plan = dir.join("noplan.json");
    std::fs::write(&no_plan, r#"{"bodies": []}"#).unwrap();
    let cases: &[(&[&str], &str)] = &[
        (
            &["plan", "--scene", "nope.json", "--goal", "0,0,0"],
            "cannot read scene `nope.json`",
        ),
        (
            &[
                "plan",
                "--scene",
                bad_json.to_str().unwrap(),
                "--goal",
                "0,0,0",
            ],
            "not a valid scene file",
        ),
        (
            &[
                "plan",
                "--scene",
                no_plan.to_str().unwrap(),
                "--goal",
                "0,0,0",
            ],
            "has no `plan` section",
        ),
        (
            &["plan", "--scene", s, "--goal", "0.5,0,0.2"],
            "inside an obstacle",
        ),
        (
            &["plan", "--scene", s, "--goal", "5,0,0.2"],
            "outside the grid",
        ),
        (
            &[
                "plan",
                "--scene",
                s,
                "--goal",
                "0.75,0,0.12",
                "--start",
                "9,9,9",
            ],
            "start [9.0, 9.0, 9.0] is outside the grid",
        ),
        (
            &["plan", "--scene", s, "--goal", "0.75,0"],
            "must be a point X,Y,Z",
        ),
        (&["plan", "--goal", "1,1"], "required"),
        (
            &["plan", "--map", "x.png", "--scene", s, "--goal", "1,1"],
            "cannot be used with",
        ),
    ];
    assert_each_fails(cases);
    let _ = std::fs::remove_dir_all(&dir);
}

fn temp(tag: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("cb-cli-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn learn_stores_a_schema_that_schema_commands_show_transfer_and_run() {
    let dir = temp("learn");
    let store = dir.join("schemas");
    let store = store.to_str().unwrap();
    let out = dir.join("out");
    let out = cb(&[
        "learn",
        "searchtrack",
        "--seeds",
        "3",
        "--episodes",
        "6",
        "--quiet",
        "--store",
        store,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("episodes until the greedy policy is optimal, over 3 seeds"),
        "{text}"
    );
    assert!(dir.join("out/searchtrack-curve.svg").exists());
    let dot = std::fs::read_to_string(dir.join("out/searchtrack-policy.dot")).unwrap();
    assert!(dot.contains("\"X\" -> \"1\" [label=\"track"), "{dot}");
    let svg = std::fs::read_to_string(dir.join("out/searchtrack-policy.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("track 1.00"), "{svg}");

    let ls = cb(&["schema", "ls", "--store", store]);
    assert!(String::from_utf8_lossy(&ls.stdout).contains("searchtrack"));
    let show = cb(&["schema", "show", "searchtrack", "--store", store]);
    let show = String::from_utf8_lossy(&show.stdout).into_owned();
    assert!(
        show.contains("in X: track") && show.contains("in -: search"),
        "{show}"
    );
    let t = cb(&[
        "schema",
        "transfer",
        "searchtrack",
        "--as",
        "right",
        "--robot",
        "dexter",
        "--map",
        "dexter/left_camera.red=dexter/right_camera.red",
        "--store",
        store,
    ]);
    assert!(t.status.success(), "{}", stderr(&t));
    let run = cb(&[
        "schema",
        "run",
        "right",
        "--episodes",
        "3",
        "--store",
        store,
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(String::from_utf8_lossy(&run.stdout).contains("reached its goal in"));

    // REACHGRAB uses the stored SEARCHTRACK; it and its SEARCHTRACK transfer to uBot-5.
    let rg = cb(&[
        "learn",
        "reachgrab",
        "--seeds",
        "1",
        "--episodes",
        "4",
        "--evaluations",
        "0",
        "--quiet",
        "--store",
        store,
        "--out",
        dir.join("out").to_str().unwrap(),
    ]);
    assert!(rg.status.success(), "{}", stderr(&rg));
    let show = cb(&["schema", "show", "reachgrab", "--store", store]);
    let show = String::from_utf8_lossy(&show.stdout).into_owned();
    assert!(
        show.contains("state: the predicates of the schema searchtrack")
            && show.contains("grab <| reach"),
        "{show}"
    );
    let t = cb(&[
        "schema",
        "transfer",
        "reachgrab",
        "--as",
        "rg_ubot",
        "--robot",
        "ubot5",
        "--map",
        "dexter/*=ubot5/*",
        "--map",
        "ubot5/left_camera.red=ubot5/camera.red",
        "--map",
        "ubot5/stereo.red=ubot5/depth.red",
        "--store",
        store,
    ]);
    assert!(t.status.success(), "{}", stderr(&t));
    assert!(String::from_utf8_lossy(&t.stdout).contains("rg_ubot.searchtrack"));
    let run = cb(&[
        "schema",
        "run",
        "rg_ubot",
        "--episodes",
        "2",
        "--store",
        store,
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    let graph = cb(&["schema", "graph", "rg_ubot", "--svg", "--store", store]);
    assert!(String::from_utf8_lossy(&graph.stdout).contains("<svg"));
    // A file that does not read is listed with the reason and kept.
    std::fs::write(dir.join("schemas/broken.schema.json"), "{").unwrap();
    let ls = cb(&["schema", "ls", "--store", store]);
    let ls = String::from_utf8_lossy(&ls.stdout).into_owned();
    assert!(ls.contains("broken") && ls.contains("unreadable"), "{ls}");
    assert!(dir.join("schemas/broken.schema.json").exists());
    assert_each_fails(&[
        (
            &["schema", "show", "nothing", "--store", store],
            "no schema `nothing`",
        ),
        (
            &["schema", "show", "broken", "--store", store],
            "not a schema",
        ),
        (
            &["schema", "rm", "../x", "--store", store],
            "is not a schema name",
        ),
        (
            &[
                "schema",
                "transfer",
                "searchtrack",
                "--as",
                "u",
                "--robot",
                "ubot5",
                "--map",
                "dexter/*=ubot5/*",
                "--store",
                store,
            ],
            "does not fit",
        ),
        (
            &[
                "schema",
                "transfer",
                "searchtrack",
                "--as",
                "u",
                "--robot",
                "dexter",
                "--map",
                "nonsense",
                "--store",
                store,
            ],
            "write FROM=TO",
        ),
        (
            &["learn", "searchtrack", "--alpha", "2", "--store", store],
            "alpha must be in (0, 1]",
        ),
        (
            &["learn", "searchtrack", "--seeds", "0", "--store", store],
            "above zero",
        ),
        (
            &[
                "learn",
                "reachgrab",
                "--share-dead-ends",
                "maybe",
                "--store",
                store,
            ],
            "invalid value 'maybe' for '--share-dead-ends <BOOL>'",
        ),
        (
            &[
                "learn",
                "reachgrab",
                "--algorithm",
                "q",
                "--share-dead-ends",
                "true",
                "--store",
                store,
            ],
            "sharing dead ends applies only to the model learner",
        ),
        (
            &[
                "learn",
                "reachgrab",
                "--store",
                dir.join("empty").to_str().unwrap(),
            ],
            "no schema `searchtrack` in the store (learn or transfer it first)",
        ),
        (
            &["learn", "reachgrab", "--depth", "0", "--store", store],
            "assemble.depth must be 1 to 4, not 0",
        ),
    ]);
    let rm = cb(&["schema", "rm", "right", "--store", store]);
    assert!(rm.status.success());
    // Learning with every episode on the direct path.
    let actors = dir.join("direct");
    let learned = cb(&[
        "learn",
        "searchtrack",
        "--seeds",
        "1",
        "--episodes",
        "2",
        "--evaluations",
        "0",
        "--direct",
        "--quiet",
        "--store",
        actors.to_str().unwrap(),
        "--out",
        dir.join("out-actors").to_str().unwrap(),
    ]);
    assert!(learned.status.success(), "{}", stderr(&learned));
    assert!(actors.join("searchtrack.schema.json").exists());
}

/// Issue 14: `cb learn --spec FILE` learns a schema a user states (TOML, or JSON), and a spec that
/// does not check is refused before learning, with the reason and what would fit.
#[test]
fn learn_takes_a_spec_of_ones_own_and_refuses_bad_ones() {
    let dir = temp("spec");
    std::fs::create_dir_all(&dir).unwrap();
    let own = r#"
name = "glance"
robot = "dexter"
state = ["hooke(right_camera.red, middle, head)"]
goals = ["1"]
[[actions]]
name = "centre"
law = "hooke(right_camera.red, middle, head)"
[[references]]
name = "middle"
value = [0.0, 0.0]
[learning]
episodes = 2
seeds = 1
evaluations = 0
"#;
    let write = |name: &str, text: &str| {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path.to_str().unwrap().to_string()
    };
    let store = dir.join("store");
    let store = store.to_str().unwrap();
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    let toml = write("glance.toml", own);
    let learned = cb(&[
        "learn", "--spec", &toml, "--quiet", "--store", store, "--out", out,
    ]);
    assert!(learned.status.success(), "{}", stderr(&learned));
    assert!(dir.join("store/glance.schema.json").exists());
    // The same spec as JSON, under another name, with a seed the tuning never saw.
    let json = write(
        "glance.json",
        r#"{"name": "glance2", "robot": "dexter", "goals": ["1"],
            "state": ["hooke(right_camera.red, middle, head)"],
            "actions": [{"name": "centre", "law": "hooke(right_camera.red, middle, head)"}],
            "references": [{"name": "middle", "value": [0.0, 0.0]}],
            "learning": {"episodes": 2, "seeds": 1, "evaluations": 0}}"#,
    );
    let learned = cb(&[
        "learn",
        "--spec",
        &json,
        "--first-seed",
        "1000",
        "--quiet",
        "--store",
        store,
        "--out",
        out,
    ]);
    assert!(learned.status.success(), "{}", stderr(&learned));
    let saved = std::fs::read_to_string(dir.join("store/glance2.schema.json")).unwrap();
    assert!(saved.contains("\"seed\": 1000"), "{saved}");

    let unknown = write(
        "unknown.toml",
        &own.replace(
            "right_camera.red, middle, head)\"]",
            "nose.red, middle, head)\"]",
        ),
    );
    let typed = write(
        "typed.toml",
        &own.replace(
            "law = \"hooke(right_camera.red, middle, head)\"",
            "law = \"hooke(right_camera.red, middle, left_arm)\"",
        ),
    );
    let broken = write("broken.toml", "name = \"x\"\nrobot = ");
    let misspelt = write("misspelt.toml", &format!("{own}\n[reward]\ngaol = 2.0\n"));
    let bad_json = write("bad.json", "{\"name\": 3}");
    assert_each_fails(&[
        (
            &["learn", "--spec", &unknown, "--store", store],
            "no resource `nose.red` on dexter; it has",
        ),
        (
            &["learn", "--spec", &typed, "--store", store],
            "effectors that fit: dexter/head",
        ),
        (
            &["learn", "--spec", &broken, "--store", store],
            "not a schema spec",
        ),
        (
            &["learn", "--spec", &misspelt, "--store", store],
            "unknown field `gaol`",
        ),
        (
            &["learn", "--spec", &bad_json, "--store", store],
            "not a schema spec",
        ),
        (
            &["learn", "--spec", &toml, "--depth", "2", "--store", store],
            "--depth: `glance` assembles no actions",
        ),
        (
            &["learn", "--spec", "no/such/spec.toml", "--store", store],
            "cannot read no/such/spec.toml",
        ),
        (&["learn", "--store", store], "required"),
        (
            &["learn", "searchtrack", "--spec", &toml, "--store", store],
            "cannot be used with",
        ),
    ]);
}
