//! The live commands as a user runs them, across processes: `cb sim` in a child process, laws
//! from `cb run` or from this process, `cb ls`, `cb stop`, bad input, and the simulator killed
//! and started again under a running law.
//!
//! Hermetic: each test's nodes meet on a unix socket of its own, multicast scouting is off,
//! every wait is bounded, and every child is killed by a guard when the test ends.

use std::process::{Command, Output, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use cb_actors::contract::LawPhase;
use cb_runtime::node::{Node, NodeConfig};
use cb_testkit::{ChildGuard, block_on, bounded, socket};

mod common;
use common::{start_sweep, text, wait_for, wait_until};

const LIMIT: Duration = Duration::from_secs(30);

fn cb() -> Command {
    common::command()
}

/// `cb sim <robot>` listening on `link`, once it serves.
fn simulator(robot: &str, link: &str) -> ChildGuard {
    simulator_with(robot, link, &[])
}

/// [`simulator`] with environment variables set.
fn simulator_with(robot: &str, link: &str, env: &[(&str, &std::path::Path)]) -> ChildGuard {
    common::serve_sim(&[robot], link, env)
}

fn run(args: &[&str]) -> Output {
    run_with(args, &[])
}

/// [`run`] with environment variables set.
fn run_with(args: &[&str], env: &[(&str, &std::path::Path)]) -> Output {
    common::run_cb(args, env, LIMIT)
}

#[test]
fn a_law_from_cb_run_drives_the_simulator_in_another_process() {
    let link = socket("run");
    let _sim = simulator("dexter", &link);
    let out = run(&[
        "run",
        "--connect",
        &link,
        "hooke(dexter/head.joints, run/look, dexter/head)",
        "--ref",
        "look=-0.35,0.95",
        "--limit",
        "20",
    ]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
    assert!(stdout.contains("quiescent: state 1"), "{stdout}");
    // Now the cameras see the ball, and stereo reads it.
    let out = run(&[
        "ls",
        "--connect",
        &link,
        "--fits",
        "hooke",
        "--type",
        "position",
    ]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        stdout.contains("dexter/stereo.red") && stdout.contains("dexter/right_hand.position"),
        "{stdout}"
    );
    assert!(!stdout.contains("head.joints"), "{stdout}");
}

/// Issue 14: `cb seq` runs laws one after another, each until quiescent (or lost), with the
/// statuses `cb run` prints; a law that does not bind ends the sequence with the reason.
#[test]
fn cb_seq_runs_laws_one_after_another() {
    let link = socket("seq");
    let _sim = simulator("dexter", &link);
    let out = run(&[
        "seq",
        "--connect",
        &link,
        "hooke(dexter/head.joints, run/look, dexter/head)",
        "hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)",
        "--ref",
        "look=-0.35,0.95",
        "--step-limit",
        "20",
    ]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
    for expected in [
        "step 1/2",
        "as cb/run/law/seq.1",
        "step 1: quiescent: state 1",
        "as cb/run/law/seq.2",
        "step 2: quiescent: state 1",
        "sequence done: quiescent, quiescent",
    ] {
        assert!(stdout.contains(expected), "`{expected}` missing:\n{stdout}");
    }
    let out = run(&[
        "seq",
        "--connect",
        &link,
        "hooke(dexter/head.joints, run/look, dexter/head)",
        "hooke(dexter/nose, dexter/stereo.red, dexter/right_arm)",
        "--ref",
        "look=-0.35,0.95",
    ]);
    let stderr = text(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("step 2: cannot bind the law: no sensor `dexter/nose`"),
        "{stderr}"
    );
    assert!(text(&out.stdout).contains("step 1: quiescent"));
    let out = run(&["seq", "--connect", &link, "spring(a/b, a/c)"]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("law 1"), "{}", text(&out.stderr));
}

/// Issue 14: `cb learn --on dexter` learns on the learner `cb sim --store` serves, prints its
/// progress, and the schema lands in that node's store; a spec that does not check is refused
/// by the learner with the reason.
#[test]
fn cb_learn_on_a_node_learns_there_into_its_store() {
    let link = socket("learn-on");
    let store = std::env::temp_dir().join(format!("cb-live-{}-learn-on", std::process::id()));
    let _ = std::fs::remove_dir_all(&store);
    let _sim = ChildGuard::spawn(
        cb().args(["sim", "dexter", "--listen", &link, "--store"])
            .arg(&store)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit()),
    )
    .expect("cb sim starts");
    let out = run(&[
        "learn",
        "searchtrack",
        "--on",
        "dexter",
        "--connect",
        &link,
        "--seeds",
        "2",
        "--episodes",
        "5",
    ]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
    assert!(
        stdout.contains("as cb/dexter/learner/searchtrack"),
        "{stdout}"
    );
    assert!(stdout.contains("over 2 seeds"), "{stdout}");
    assert!(
        stdout.contains("saved searchtrack in the store of `dexter`"),
        "{stdout}"
    );
    assert!(store.join("searchtrack.schema.json").exists());
    let bad = store.join("bad.toml");
    std::fs::write(
        &bad,
        "name = \"bad\"\nrobot = \"dexter\"\ngoals = [\"1\"]\nstate = [\"hooke(nose.red, c, head)\"]\n",
    )
    .unwrap();
    let out = run(&[
        "learn",
        "--spec",
        bad.to_str().unwrap(),
        "--on",
        "dexter",
        "--connect",
        &link,
    ]);
    let stderr = text(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("no resource `nose.red` on dexter"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&store);
}

/// `cb run --on dexter` starts the law on the robot's own node through its manager (reading the
/// frames in process), watches it from here, and stops it when it is done; a law that does not
/// bind there is refused with the manager's reason.
#[test]
fn cb_run_on_the_robots_node_runs_the_law_there() {
    let link = socket("on");
    let _sim = simulator("dexter", &link);
    let out = run(&[
        "run",
        "--connect",
        &link,
        "--on",
        "dexter",
        "--name",
        "centre",
        "joint_centring(dexter/head.joints, dexter/head)",
        "--limit",
        "20",
    ]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
    assert!(stdout.contains("as cb/dexter/law/centre"), "{stdout}");
    assert!(stdout.contains("quiescent: state 1"), "{stdout}");
    // Stopped by this process when done: the manager no longer lists it as running.
    let node = Node::start(&NodeConfig::new("probe", &[], &[&link])).unwrap();
    let uri = cb_runtime::wire::Uri::new("dexter", "manager", "laws").unwrap();
    let listing = bounded(LIMIT, "the manager's listing", async {
        node.call(&uri, cb_runtime::wire::Operation::Get)
            .await
            .unwrap()
    });
    assert!(
        listing["laws"]
            .get("centre")
            .is_none_or(|l| l["phase"] != "running"),
        "{listing}"
    );

    let out = run(&[
        "run",
        "--connect",
        &link,
        "--on",
        "dexter",
        "hooke(dexter/head.joints, dexter/right_hand.position, dexter/head)",
    ]);
    let err = text(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("cannot bind the law on `dexter`"), "{err}");
}

/// One control cycle is one trace across the robot's process and the law's: the robot's
/// `cb.frame`, the law's `cb.cycle` with each controller's `cb.evaluate` and the `cb.compose`
/// inside it, and the robot's `cb.command` taking the law's command, all under one trace id, as
/// the two processes' trace files record them.
#[test]
fn one_control_cycle_is_one_trace_across_the_robot_and_the_law() {
    let dir = std::env::temp_dir().join(format!("cb-cycle-trace-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (robot_trace, law_trace) = (dir.join("robot.json"), dir.join("law.json"));
    let link = socket("cycletrace");
    let mut sim = simulator_with("dexter", &link, &[("CB_TRACE_CHROME", &robot_trace)]);
    let out = run_with(
        &[
            "run",
            "--connect",
            &link,
            "joint_centring(dexter/right_arm.joints, dexter/right_arm) \
             <| joint_centring(dexter/head.joints, dexter/head)",
            "--limit",
            "10",
        ],
        &[("CB_TRACE_CHROME", &law_trace)],
    );
    assert!(
        !text(&out.stderr).contains("panicked"),
        "{}",
        text(&out.stderr)
    );
    assert!(
        sim.interrupt(LIMIT),
        "cb sim ends on Ctrl-C, writing its trace"
    );
    let events = |path: &std::path::Path| -> Vec<serde_json::Value> {
        let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        serde_json::from_slice::<Vec<serde_json::Value>>(&bytes)
            .unwrap_or_else(|e| panic!("{} is not a trace: {e}", path.display()))
    };
    let (robot, law) = (events(&robot_trace), events(&law_trace));
    let ids = |events: &[serde_json::Value], name: &str| -> std::collections::BTreeSet<String> {
        events
            .iter()
            .filter(|e| e["name"] == name)
            .filter_map(|e| e["args"]["trace_id"].as_str().map(str::to_string))
            .collect()
    };
    let frames = ids(&robot, "cb.frame");
    let commands = ids(&robot, "cb.command");
    let cycles = ids(&law, "cb.cycle");
    let (evaluations, compositions) = (ids(&law, "cb.evaluate"), ids(&law, "cb.compose"));
    let whole: Vec<&String> = cycles
        .iter()
        .filter(|t| {
            frames.contains(*t)
                && commands.contains(*t)
                && evaluations.contains(*t)
                && compositions.contains(*t)
        })
        .collect();
    assert!(
        !whole.is_empty(),
        "no cycle traced from frame to command: {} frames, {} commands, {} cycles",
        frames.len(),
        commands.len(),
        cycles.len()
    );
    // Within the law's process, the controllers' evaluations and the composition of a traced
    // cycle run inside it (on the node's arbiter, the cycle's thread).
    let id = whole[0];
    let span = |name: &str| -> Vec<&serde_json::Value> {
        law.iter()
            .filter(|e| e["name"] == name && e["args"]["trace_id"] == id.as_str())
            .collect()
    };
    let begin = |e: &serde_json::Value| e["ts"].as_f64().unwrap();
    let cycle = span("cb.cycle");
    let (start, end) = (
        cycle.iter().map(|e| begin(e)).fold(f64::INFINITY, f64::min),
        cycle.iter().map(|e| begin(e)).fold(0.0, f64::max),
    );
    for inner in span("cb.evaluate").into_iter().chain(span("cb.compose")) {
        let t = begin(inner);
        assert!(
            (start..=end).contains(&t),
            "{} at {t} lies outside its cycle ({start}..{end})",
            inner["name"]
        );
        assert_eq!(inner["tid"], cycle[0]["tid"], "on the cycle's thread");
    }
    assert_eq!(
        span("cb.evaluate")
            .iter()
            .filter(|e| e["ph"] == "B")
            .count(),
        2,
        "one evaluation per controller"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every `cb` command honours `CB_TRACE_CHROME`: its calls show as `cb.call` spans in a trace
/// file Perfetto opens.
#[test]
fn cb_commands_write_a_trace_when_asked() {
    let link = socket("trace");
    let _sim = simulator("dexter", &link);
    let trace = std::env::temp_dir().join(format!("cb-trace-ls-{}.json", std::process::id()));
    let _ = std::fs::remove_file(&trace);
    let out = run_with(
        &["ls", "--connect", &link, "--fits", "hooke"],
        &[("CB_TRACE_CHROME", &trace)],
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let written = std::fs::read_to_string(&trace).expect("the trace file is written");
    assert!(written.contains("cb.call"), "{written}");
    let _ = std::fs::remove_file(&trace);
}

#[test]
fn cb_stop_stops_a_law_held_by_cb_run_in_another_process() {
    let link = socket("stop");
    let _sim = simulator("dexter", &link);
    let held = cb()
        .args([
            "run",
            "--connect",
            &link,
            "--hold",
            "--name",
            "held",
            "hooke(dexter/head.joints, run/look, dexter/head)",
            "--ref",
            "look=0.3,0.5",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut held = ChildGuard(held);
    // Stop it once it is there.
    let start = Instant::now();
    let stopped = loop {
        let out = run(&["stop", "held", "--connect", &link]);
        if out.status.success() {
            break text(&out.stdout);
        }
        assert!(
            start.elapsed() < LIMIT,
            "the law never appeared: {}",
            text(&out.stderr)
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    assert!(stopped.contains("stopped cb/run/law/held"), "{stopped}");
    let start = Instant::now();
    while held.0.try_wait().unwrap().is_none() {
        assert!(start.elapsed() < LIMIT, "cb run did not end");
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = std::mem::replace(&mut held.0, cb().arg("--version").spawn().unwrap())
        .wait_with_output()
        .unwrap();
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
    assert!(stdout.contains("stopped: state"), "{stdout}");
}

#[test]
fn bad_laws_and_bad_input_get_clear_errors() {
    let link = socket("bad");
    let _sim = simulator("dexter", &link);
    let bad_scene = std::env::temp_dir()
        .join(format!("cb-live-{}-scene.json", std::process::id()))
        .display()
        .to_string();
    std::fs::write(&bad_scene, r#"{"bodys": []}"#).unwrap();
    let cases: &[(&[&str], &str)] = &[
        (
            &[
                "run",
                "--connect",
                &link,
                "hooke(dexter/nothing, dexter/stereo.red, dexter/right_arm)",
            ],
            "no sensor `dexter/nothing`",
        ),
        (
            &[
                "run",
                "--connect",
                &link,
                "hooke(dexter/right_arm.joints, dexter/stereo.red, dexter/right_arm)",
            ],
            "position",
        ),
        (
            &["run", "--connect", &link, "spring(a/b, a/c)"],
            "not a potential",
        ),
        (
            &["run", "--connect", &link, "{\"controllers\": 3}"],
            "not a control law in JSON",
        ),
        (
            &[
                "run",
                "--connect",
                &link,
                "hooke(dexter/head.joints, run/look, dexter/head)",
                "--ref",
                "look=a,b",
            ],
            "must be numbers",
        ),
        (
            &[
                "run",
                "--connect",
                &link,
                "hooke(dexter/head.joints, run/look, dexter/head)",
                "--ref",
                "look=1,2,3",
            ],
            "2 values, got 3",
        ),
        (
            &[
                "run",
                "--connect",
                &link,
                "hooke(dexter/head.joints, run/look, dexter/head)",
                "--ref",
                "other=1,2",
            ],
            "no controller of the law uses `run/other`",
        ),
        (&["stop", "--connect", &link], "no running law"),
        (
            &["ls", "--connect", &link, "--fits", "spring"],
            "not a potential",
        ),
        (
            &["ls", "--connect", &link, "--kind", "robots"],
            "`robots` is not a service kind",
        ),
        (
            &[
                "sim",
                "dexter",
                "--scene",
                "models/missing.json",
                "--listen",
                &link,
            ],
            "cannot read scene",
        ),
        (
            &["sim", "dexter", "--watchdog", "0", "--listen", &link],
            "watchdog must be above zero",
        ),
    ];
    for (args, expected) in cases {
        let out = run(args);
        let err = text(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(err.contains(expected), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn killing_the_simulator_turns_its_controllers_to_absent_and_a_restarted_one_is_picked_up() {
    let link = socket("kill");
    let mut sim = simulator("dexter", &link);
    let node = Arc::new(Node::start(&NodeConfig::new("test", &[], &[&link])).unwrap());
    block_on(async {
        // Still active when the simulator dies.
        let (mut law, _look) = start_sweep(&node).await;
        wait_for(&mut law, "0").await;
        sim.kill();
        let lost = wait_for(&mut law, "-").await;
        assert_eq!(lost.phase, LawPhase::Lost);
        assert!(lost.controllers[0].phi.is_none());
        assert!(
            !law.is_finished(),
            "the law keeps running, without commanding"
        );
        // A simulator started again on the same link is picked up by the running law: its
        // frames come back.
        let _ = std::fs::remove_file(link.trim_start_matches("unixsock-stream/"));
        // (`simulator` blocks on its own runtime: from a thread of its own.)
        let _again = std::thread::scope(|s| s.spawn(|| simulator("dexter", &link)).join())
            .expect("the simulator starts again");
        // (Its clock starts over, but at ten times real time it may pass the old one's before
        // the link is back, so the test does not compare them. Nor does it wait for `0`: at ten
        // times real time the head may reach the far reference before a status is read.)
        let back = wait_until(&mut law, "a value again", |s| {
            s.controllers[0].phi.is_some()
        })
        .await;
        assert_eq!(back.phase, LawPhase::Running);
        law.stop().await;
    });
}
