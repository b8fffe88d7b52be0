//! Robots of a user's own (issue 18), as a user brings them: two arms used nowhere else
//! (`examples/robots/`: pedestal6 and desk5) served by `cb sim --robot-file`, listed by `cb ls`,
//! driven by a reach law from `cb run`; a REACHGRAB learned on Dexter transferred onto the one
//! whose types allow it and run there without retraining, and refused with the reason on the
//! other; bad description files refused with clear errors.
//!
//! Hermetic: each test's nodes meet on a unix socket of its own, multicast scouting is off,
//! every wait is bounded, and every child is killed by a guard when the test ends.

use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;

use cb_testkit::{ChildGuard, socket};

mod common;
use common::text;

const LIMIT: Duration = Duration::from_secs(60);

fn robots(file: &str) -> String {
    format!("examples/robots/{file}")
}

/// `cb sim` with `args`, listening on `link`, once its effectors are served.
fn simulator(args: &[&str], link: &str) -> ChildGuard {
    common::serve_sim(args, link, &[])
}

/// `cb args` to its end (learning takes a while in a debug build).
fn run(args: &[&str]) -> Output {
    common::run_cb(args, &[], LIMIT * 5)
}

/// `cb args` succeeds; its stdout.
fn ok(args: &[&str]) -> String {
    let out = run(args);
    let stdout = text(&out.stdout);
    assert!(
        out.status.success(),
        "cb {args:?}\n{stdout}\n{}",
        text(&out.stderr)
    );
    stdout
}

/// `cb args` fails; its stderr.
fn fails(args: &[&str]) -> String {
    let out = run(args);
    assert!(!out.status.success(), "cb {args:?} succeeded");
    text(&out.stderr)
}

fn temp(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cb-robots-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn each_arm_is_served_listed_and_reaches_a_set_point() {
    let pedestal = robots("pedestal6.robot.toml");
    let (desk, desk_urdf) = (robots("desk5.robot.toml"), robots("desk5.urdf"));
    let cases: [(&[&str], &str, &str, &str); 2] = [
        (
            &["--robot-file", &pedestal],
            "pedestal6",
            "hooke(pedestal6/hand.position, run/target, pedestal6/arm)",
            "target=0.55,-0.3,0.85",
        ),
        // `--robot` is the same option, as the issue writes it; the URDF given apart.
        (
            &["--urdf", &desk_urdf, "--robot", &desk],
            "desk5",
            "hooke(desk5/gripper.position, run/target, desk5/arm)",
            "target=0.6,-0.15,0.85",
        ),
    ];
    for (args, robot, law, target) in cases {
        let link = socket(robot);
        let _sim = simulator(args, &link);
        let listed = ok(&["ls", "--connect", &link]);
        for resource in ["arm", "arm.joints", "camera.red", "depth.red"] {
            assert!(
                listed.contains(&format!("{robot}/{resource}")),
                "{robot}/{resource} not in\n{listed}"
            );
        }
        let fits = ok(&[
            "ls",
            "--connect",
            &link,
            "--fits",
            "hooke",
            "--type",
            "position",
        ]);
        assert!(fits.contains(&format!("{robot}/depth.red")), "{fits}");
        // pedestal6's arm is solid: its pushes into the table are a sensor of its own.
        if robot == "pedestal6" {
            assert!(listed.contains("pedestal6/arm.collision"), "{listed}");
        }
        let out = ok(&[
            "run",
            "--connect",
            &link,
            law,
            "--ref",
            target,
            "--limit",
            "30",
        ]);
        assert!(out.contains("quiescent: state 1"), "{robot}: {out}");
    }
}

#[test]
fn a_reachgrab_learned_on_dexter_runs_on_pedestal6_and_is_refused_on_desk5() {
    let dir = temp("transfer");
    let store = dir.join("schemas");
    let store = store.to_str().unwrap();
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    for (spec, episodes) in [("searchtrack", "8"), ("reachgrab", "40")] {
        ok(&[
            "learn",
            spec,
            "--seeds",
            "1",
            "--episodes",
            episodes,
            "--evaluations",
            "0",
            "--direct",
            "--quiet",
            "--store",
            store,
            "--out",
            out,
        ]);
    }
    let pedestal = robots("pedestal6.robot.toml");
    let maps = [
        "dexter/*=pedestal6/*",
        "pedestal6/left_camera.red=pedestal6/camera.red",
        "pedestal6/stereo.red=pedestal6/depth.red",
        "pedestal6/right_hand.position=pedestal6/hand.position",
        "pedestal6/right_arm=pedestal6/arm",
        "pedestal6/right_hand.contact=pedestal6/hand.contact",
        "pedestal6/right_hand=pedestal6/hand",
    ];
    let mut args = vec![
        "schema",
        "transfer",
        "reachgrab",
        "--as",
        "rg_pedestal",
        "--robot-file",
        &pedestal,
        "--store",
        store,
    ];
    for m in &maps {
        args.extend(["--map", m]);
    }
    let saved = ok(&args);
    assert!(saved.contains("rg_pedestal.searchtrack"), "{saved}");
    let ran = ok(&[
        "schema",
        "run",
        "rg_pedestal",
        "--episodes",
        "10",
        "--direct",
        "--robot-file",
        &pedestal,
        "--store",
        store,
    ]);
    let rate: f64 = ran
        .split("reached its goal in ")
        .nth(1)
        .and_then(|r| r.split('%').next())
        .and_then(|r| r.trim().parse().ok())
        .unwrap_or_else(|| panic!("{ran}"));
    assert!(
        rate >= 30.0,
        "the transferred REACHGRAB grasps the ball on pedestal6: {ran}"
    );
    // A schema bound to pedestal6 does not run on another robot, nor without its file.
    let err = fails(&["schema", "run", "rg_pedestal", "--store", store]);
    assert!(
        err.contains("not a built-in simulated robot") && err.contains("description file"),
        "{err}"
    );

    // desk5's camera is fixed: SEARCHTRACK's saccades have no head to move.
    let (desk, desk_urdf) = (robots("desk5.robot.toml"), robots("desk5.urdf"));
    let err = fails(&[
        "schema",
        "transfer",
        "searchtrack",
        "--as",
        "st_desk",
        "--robot-file",
        &desk,
        "--urdf",
        &desk_urdf,
        "--map",
        "dexter/*=desk5/*",
        "--map",
        "desk5/left_camera.red=desk5/camera.red",
        "--store",
        store,
    ]);
    assert!(
        err.contains("does not fit") && err.contains("desk5/head"),
        "{err}"
    );
    assert!(!Path::new(store).join("st_desk.schema.json").exists());
}

#[test]
fn bad_robot_descriptions_get_clear_errors() {
    let dir = temp("bad");
    let good = std::fs::read_to_string(robots("pedestal6.robot.toml")).unwrap();
    let urdf = std::fs::canonicalize(robots("pedestal6.urdf")).unwrap();
    let write = |name: &str, text: &str| {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path.to_str().unwrap().to_string()
    };
    let typo = write(
        "typo.robot.toml",
        &good.replace("tip = \"grasp\"", "tip = \"wrist3\""),
    );
    let no_urdf = write("lost.robot.toml", &good);
    let bad_urdf = write("bad.urdf", "<robot name=\"x\"><link name=\"a\"/>");
    let cases: [(Vec<&str>, &str); 6] = [
        (
            vec![
                "sim",
                "--robot-file",
                &typo,
                "--urdf",
                urdf.to_str().unwrap(),
            ],
            "effector `arm`: the URDF has no link `wrist3`; its links: base_link",
        ),
        (vec!["sim", "--robot-file", &no_urdf], "cannot read"),
        (
            vec!["sim", "--robot-file", &no_urdf, "--urdf", &bad_urdf],
            "the URDF: ",
        ),
        (
            vec!["sim"],
            "give a robot: dexter, ubot5 or --robot-file FILE",
        ),
        (
            vec!["sim", "dexter", "--robot-file", &no_urdf],
            "give a built-in robot or --robot-file FILE, not both",
        ),
        (
            vec![
                "schema",
                "transfer",
                "x",
                "--as",
                "y",
                "--robot-file",
                "/nonexistent.robot.toml",
            ],
            "robot description `/nonexistent.robot.toml`: cannot read",
        ),
    ];
    for (args, reason) in cases {
        let err = fails(&args);
        assert!(err.contains(reason), "cb {args:?}: {err}");
    }
}

/// A spec written for the robot of one's own learns there: here with its description file, or
/// on the learner `cb sim --robot-file ... --store` serves beside it; the learned schema runs.
#[test]
fn a_spec_for_ones_own_robot_learns_here_and_on_its_node() {
    let dir = temp("learn");
    let pedestal = robots("pedestal6.robot.toml");
    let spec = std::fs::read_to_string("specs/searchtrack.toml")
        .unwrap()
        .replace("name = \"searchtrack\"", "name = \"look\"")
        .replace("robot = \"dexter\"", "robot = \"pedestal6\"")
        .replace("left_camera.red", "camera.red");
    let spec_file = dir.join("look.toml");
    std::fs::write(&spec_file, spec).unwrap();
    let spec_file = spec_file.to_str().unwrap();
    let here = dir.join("here");
    let here = here.to_str().unwrap();
    let learn = |extra: &[&str]| {
        let mut args = vec![
            "learn",
            "--spec",
            spec_file,
            "--seeds",
            "1",
            "--episodes",
            "6",
            "--quiet",
            "--direct",
            "--out",
            here,
            "--store",
            here,
        ];
        args.extend(extra);
        run(&args)
    };
    let refused = learn(&[]);
    assert!(!refused.status.success());
    let err = text(&refused.stderr);
    assert!(
        err.contains("no simulated robot `pedestal6`: the simulator has dexter, ubot5; for a robot of your own give its description file"),
        "{err}"
    );
    let learned = learn(&["--robot-file", &pedestal]);
    assert!(learned.status.success(), "{}", text(&learned.stderr));
    let ran = ok(&[
        "schema",
        "run",
        "look",
        "--episodes",
        "4",
        "--robot-file",
        &pedestal,
        "--store",
        here,
    ]);
    assert!(ran.contains("look: reached its goal in"), "{ran}");

    let link = socket("learn-pedestal");
    let store = dir.join("node");
    let _sim = simulator(
        &[
            "--robot-file",
            &pedestal,
            "--store",
            store.to_str().unwrap(),
        ],
        &link,
    );
    let on = ok(&[
        "learn",
        "--spec",
        spec_file,
        "--on",
        "pedestal6",
        "--connect",
        &link,
        "--seeds",
        "1",
        "--episodes",
        "4",
    ]);
    assert!(
        on.contains("saved look in the store of `pedestal6`"),
        "{on}"
    );
    assert!(store.join("look.schema.json").exists());
}
