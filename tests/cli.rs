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
    let model = cb_services::RobotModel::from_urdf_file("models/panda.urdf").unwrap();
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
    for (args, expected) in cases {
        let out = cb(args);
        assert!(!out.status.success(), "{args:?} succeeded");
        let err = stderr(&out);
        assert!(err.contains(expected), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn joint_values_outside_the_limits_warn() {
    let out = cb(&["robot", "inspect", "models/panda.urdf", "--q=0,0,0,0,0,0,0"]);
    assert!(out.status.success());
    assert!(stderr(&out).contains("warning: 0 is outside the range of joint `panda_joint4`"));
}
