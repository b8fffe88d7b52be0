use std::path::{Path, PathBuf};

use cb_actors::Robot;
use cb_services::math::Vector3;

use super::*;
use crate::sim::{Sim, SimConfig};

fn example(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/robots")
        .join(file)
}

const PEDESTAL: &str = include_str!("../../../examples/robots/pedestal6.robot.toml");
const PEDESTAL_URDF: &str = include_str!("../../../examples/robots/pedestal6.urdf");

fn joints(model: &Model, effector: &str) -> Vec<String> {
    model
        .effectors()
        .iter()
        .find(|e| e.name == effector)
        .unwrap_or_else(|| panic!("no effector {effector}"))
        .joints
        .clone()
}

#[test]
fn the_built_in_robots_are_their_description_files() {
    for (name, text, urdf) in BUILTIN {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
        let file = dir.join(format!("{name}.robot.toml"));
        assert_eq!(std::fs::read_to_string(&file).unwrap(), text);
        assert_eq!(
            std::fs::read_to_string(dir.join(format!("{name}.urdf"))).unwrap(),
            urdf
        );
        let loaded = Model::load(&file, None).unwrap();
        assert_eq!(loaded.name(), name);
        assert_eq!(loaded.sensors(), Model::builtin(name).unwrap().sensors());
    }
    assert!(Model::builtin("mars").is_none());
    let dexter = Model::dexter();
    assert_eq!(
        joints(&dexter, "right_arm"),
        (1..=7).map(|i| format!("right_j{i}")).collect::<Vec<_>>()
    );
    assert_eq!(
        joints(&dexter, "left_hand"),
        ["left_f1", "left_f2", "left_f3"]
    );
    assert_eq!(joints(&dexter, "head"), ["head_pan", "head_tilt"]);
    let ubot = Model::ubot5();
    assert_eq!(joints(&ubot, "base"), ["base_x", "base_y", "base_yaw"]);
    assert_eq!(ubot.effectors()[1].home, [0.3, 0.0, 0.0, 0.0]);
    assert!(ubot.placement(true) == ubot.placement(false));
    assert!(dexter.placement(true) != dexter.placement(false));
}

#[test]
fn the_example_robots_are_served_with_the_contracts_of_dexter() {
    let pedestal = Model::load(&example("pedestal6.robot.toml"), None).unwrap();
    let desk = Model::load(&example("desk5.robot.toml"), Some(&example("desk5.urdf"))).unwrap();
    let types = |model: &Model| {
        let sim = Sim::new(model, model.default_world(), SimConfig::default()).unwrap();
        sim.resources()
            .resources()
            .iter()
            .map(|r| format!("{} {} {}", r.name, r.role, r.ty))
            .collect::<Vec<_>>()
    };
    let p = types(&pedestal);
    for line in [
        "arm effector configuration(pedestal6.arm, 6)",
        "hand effector configuration(three_finger_hand, 3)",
        "head effector configuration(pan_tilt, 2)",
        "hand.contact feedback contact(3)",
        "arm.collision feedback contact(2)",
        "hand.position feedback position",
        "camera.red feedback heading(image_plane)",
        "depth.red reference position",
    ] {
        assert!(p.iter().any(|l| l == line), "{line} not in {p:#?}");
    }
    let d = types(&desk);
    for line in [
        "arm effector configuration(desk5.arm, 5)",
        "gripper effector configuration(desk5.gripper, 2)",
        "gripper.contact feedback contact(2)",
        "depth.red reference position",
    ] {
        assert!(d.iter().any(|l| l == line), "{line} not in {d:#?}");
    }
}

#[test]
fn a_mounted_robot_senses_in_the_world_frame() {
    let unmounted = PEDESTAL.replace("mount = { position = [0.05, -0.25, 0.70] }", "");
    let at = |text: &str| {
        let model = description::parse(text, PEDESTAL_URDF).unwrap();
        let sim = Sim::new(&model, model.default_world(), SimConfig::default()).unwrap();
        let p = sim.reading("hand.position").unwrap().value.clone().unwrap();
        Vector3::new(p.values()[0], p.values()[1], p.values()[2])
    };
    let moved = at(PEDESTAL) - at(&unmounted);
    assert!(
        (moved - Vector3::new(0.05, -0.25, 0.70)).norm() < 1e-4,
        "{moved}"
    );
    // The camera, mounted at Dexter's head height, sees the red ball on the table.
    let model = description::parse(PEDESTAL, PEDESTAL_URDF).unwrap();
    let mut sim = Sim::new(&model, model.default_world(), SimConfig::default()).unwrap();
    sim.place("head", &[-0.35, 0.95]).unwrap();
    assert!(sim.reading("camera.red").unwrap().value.is_some());
    assert!(sim.reading("depth.red").unwrap().value.is_some());
}

#[test]
fn bad_descriptions_are_refused_with_the_reason() {
    let err = |from: &str, to: &str| {
        assert!(PEDESTAL.contains(from), "{from}");
        description::parse(&PEDESTAL.replacen(from, to, 1), PEDESTAL_URDF)
            .map(|_| ())
            .unwrap_err()
            .to_string()
    };
    let long_camera = format!("name = \"{}\"\nlink", "c".repeat(124));
    for (from, to, reason) in [
        ("name = \"arm\"", "nmae = \"arm\"", "unknown field `nmae`"),
        (
            "tip = \"grasp\"",
            "tip = \"wrist_9\"",
            "effector `arm`: the URDF has no link `wrist_9`; its links: base_link, shoulder_link",
        ),
        (
            "base = \"base_link\"",
            "base = \"mast\"",
            "effector `arm`: link `grasp` is not below link `mast`",
        ),
        (
            "tip = \"grasp\"",
            "tip = \"mast\"",
            "effector `arm`: no joint moves between `base_link` and `mast`",
        ),
        (
            "base = \"base_link\"",
            "base = \"grasp\"",
            "no joint moves between `grasp` and `grasp`",
        ),
        (
            "tip = \"grasp\"",
            "tip = \"grasp\"\ntips = [\"palm\"]",
            "give `tip` (a chain from `base` to it) or `tips`",
        ),
        (
            "home = [0.0, 0.5, 1.2, 0.8, 0.0, 0.0]",
            "home = [0.0, 0.5]",
            "effector `arm`: home has 2 values for its 6 joints",
        ),
        (
            "bodies = [{ from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.05 },\n          { from = \"forearm_link\", to = \"wrist_1_link\", radius = 0.04 }]",
            "bodies = [{ from = \"upper_arm_link\", to = \"elbow\", radius = 0.04 }]",
            "effector `arm`: body `upper_arm_link`..`elbow`: the URDF has no link `elbow`",
        ),
        (
            "bodies = [{ from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.05 },\n          { from = \"forearm_link\", to = \"wrist_1_link\", radius = 0.04 }]",
            "bodies = [{ from = \"forearm_link\", to = \"forearm_link\", radius = 0.04 }]",
            "body `forearm_link`..`forearm_link`: its two ends are one link",
        ),
        (
            "bodies = [{ from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.05 },\n          { from = \"forearm_link\", to = \"wrist_1_link\", radius = 0.04 }]",
            "bodies = [{ from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.0 }]",
            "radius must be above 0 and at most 0.5 m, got 0",
        ),
        (
            "bodies = [{ from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.05 },\n          { from = \"forearm_link\", to = \"wrist_1_link\", radius = 0.04 }]",
            "bodies = [{ from = \"upper_arm_link\", to = \"forearm_link\", radius = nan }]",
            "radius must be above 0 and at most 0.5 m, got NaN",
        ),
        (
            "bodies = [{ from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.05 },\n          { from = \"forearm_link\", to = \"wrist_1_link\", radius = 0.04 }]",
            "bodies = [{ from = \"upper_arm_link\", to = \"forearm_link\", radius = 2.0 }]",
            "radius must be above 0 and at most 0.5 m, got 2",
        ),
        (
            "bodies = [{ from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.05 },\n          { from = \"forearm_link\", to = \"wrist_1_link\", radius = 0.04 }]",
            "bodies = [{ from = \"base_link\", to = \"mast\", radius = 0.04 }]",
            "body `base_link`..`mast`: neither end is moved by the effector's joints",
        ),
        (
            "bodies = [{ from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.05 },\n          { from = \"forearm_link\", to = \"wrist_1_link\", radius = 0.04 }]",
            "bodies = [{ from = \"upper_arm_link\", radius = 0.04 }]",
            "missing field `to`",
        ),
        (
            "bodies = [{ from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.05 },\n          { from = \"forearm_link\", to = \"wrist_1_link\", radius = 0.04 }]",
            "bodies = [{ from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }, { from = \"upper_arm_link\", to = \"forearm_link\", radius = 0.04 }]",
            "effector `arm`: at most 16 bodies, got 17",
        ),
        (
            "base = \"palm\"",
            "base = \"wrist_2_link\"",
            "effector `hand`: joint `wrist_3` is already moved by another effector",
        ),
        (
            "name = \"head\"",
            "name = \"arm\"",
            "the name `arm` is used twice",
        ),
        (
            "name = \"hand.position\"",
            "name = \"camera\"",
            "the name `camera` is used twice",
        ),
        (
            "name = \"hand.position\"",
            "name = \"camera.red\"",
            "camera `camera`: the name `camera.red` is used twice",
        ),
        (
            "name = \"hand.position\"",
            "name = \"depth.blue\"",
            "camera `camera`: the name `depth.blue` is used twice",
        ),
        (
            "name = \"camera\"\nlink",
            long_camera.as_str(),
            "is longer than 128 bytes",
        ),
        (
            "name = \"hand\"",
            "name = \"my hand\"",
            "effector `my hand`: invalid resource name `my hand`: only ASCII letters",
        ),
        (
            "name = \"pedestal6\"",
            "name = \"a/b\"",
            "`a/b` cannot name a node",
        ),
        (
            "max_velocity = 3.0",
            "max_velocity = -3.0",
            "effector `head`: max_velocity must be above zero",
        ),
        (
            "link = \"camera_link\"",
            "link = \"eye\"",
            "camera `camera`: the URDF has no link `eye`",
        ),
        (
            "z = 0.74 }\nreach",
            "z = 0.74, w = 1 }\nreach",
            "unknown field `w`",
        ),
        (
            "x = [0.4, 1.0]",
            "x = [1.0, 0.4]",
            "placement.reach: each range is [low, high] with low below high",
        ),
        (
            "name = \"red_ball\"",
            "name = \"green_ball\"",
            "placement: episodes place the object `red_ball`",
        ),
        (
            "type = \"ball\", radius = 0.04",
            "type = \"ball\", radius = -0.04",
            "bodies: body `red_ball`: a radius must be a finite number above zero",
        ),
        (
            "urdf = \"pedestal6.urdf\"",
            "urdf = 3",
            "invalid type: integer `3`",
        ),
        (
            "tips = [\"finger_1_tip\", \"finger_2_tip\", \"finger_3_tip\"]",
            "tips = []",
            "a hand has 1 to 5 fingertips, got 0",
        ),
        (
            "[[cameras]]",
            "[stereo]\nleft = \"camera\"\nright = \"eye\"\n\n[[cameras]]",
            "stereo: no camera `eye`; the cameras: camera",
        ),
    ] {
        let got = err(from, to);
        assert!(got.contains(reason), "{from} -> {to}: {got}");
    }
    // A `[[planning]]` grid appended, each with its reason.
    for (grid, reason) in [
        (
            "cell = 0.0",
            "planning[0]: the cell size must be above zero",
        ),
        (
            "margin = -0.1",
            "planning[0]: the margin must be at least zero",
        ),
        (
            "min = [0.0, 0.0, 0.0]",
            "planning[0]: give both `min` and `max`",
        ),
        (
            "min = [1.0, 0.0, 0.0]\nmax = [0.0, 1.0, 1.0]",
            "planning[0]: the box is [min, max] with min below max",
        ),
        (
            "cell = 0.001\nmin = [0.0, 0.0, 0.0]\nmax = [1.0, 1.0, 1.0]",
            "more than 1048576",
        ),
        (
            "sensors = [\"camera.red\"]",
            "`camera.red` is not a position sensor; the position sensors: hand.position",
        ),
        ("slab = [0.5, 0.0]", "the slab is [bottom, top]"),
        ("cell = nan", "is not a finite number"),
        ("sensor = [\"hand.position\"]", "unknown field `sensor`"),
    ] {
        let text = format!("{PEDESTAL}\n[[planning]]\n{grid}\n");
        let got = description::parse(&text, PEDESTAL_URDF)
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(got.contains(reason), "{grid}: {got}");
    }
    let twice = format!(
        "{PEDESTAL}\n[[planning]]\nsensors = [\"hand.position\"]\n\n[[planning]]\nsensors = [\"hand.position\"]\n"
    );
    let got = description::parse(&twice, PEDESTAL_URDF)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(got.contains("`hand.position` is in two grids"), "{got}");
    let no_effectors = "name = \"x\"\neffectors = []\n";
    assert!(
        description::parse(no_effectors, PEDESTAL_URDF)
            .unwrap_err()
            .to_string()
            .contains("effectors: none given")
    );
    assert!(
        description::parse(PEDESTAL, "<robot")
            .unwrap_err()
            .to_string()
            .starts_with("the URDF: ")
    );
    let missing = Model::load(Path::new("/nonexistent/robot.toml"), None).unwrap_err();
    assert!(
        missing
            .to_string()
            .contains("cannot read /nonexistent/robot.toml")
    );
    let no_urdf = Model::load(&example("desk5.robot.toml"), None).unwrap_err();
    assert!(
        no_urdf
            .to_string()
            .contains("give `urdf = \"FILE\"` in it, or --urdf"),
        "{no_urdf}"
    );
}

proptest::proptest! {
    #![proptest_config(proptest::test_runner::Config {
        cases: 256,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0xDE5C),
        failure_persistence: None,
        ..proptest::test_runner::Config::default()
    })]

    /// A description with bytes replaced or cut is read or refused with a reason, never a panic;
    /// a robot it gives builds.
    #[test]
    fn mutated_descriptions_are_read_or_refused(
        edits in proptest::collection::vec(
            proptest::prelude::any::<(proptest::sample::Index, u8)>(),
            0..6,
        ),
        cut in 0..PEDESTAL.len() + 1,
    ) {
        let mut bytes = PEDESTAL.as_bytes()[..cut].to_vec();
        for (at, byte) in edits {
            if !bytes.is_empty() {
                let i = at.index(bytes.len());
                bytes[i] = byte;
            }
        }
        match description::parse(&String::from_utf8_lossy(&bytes), PEDESTAL_URDF) {
            Ok(model) => {
                proptest::prop_assert!(Sim::new(&model, model.default_world(), SimConfig::default()).is_ok());
            }
            Err(e) => proptest::prop_assert!(!e.to_string().is_empty()),
        }
    }
}

proptest::proptest! {
    #![proptest_config(proptest::test_runner::Config {
        cases: 128,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x0A3E5),
        failure_persistence: None,
        ..proptest::test_runner::Config::default()
    })]

    /// Whatever names a description gives its sensors and effectors, from names that clash
    /// with what the robot serves of itself, it is refused or it builds and lists its resources.
    #[test]
    fn any_names_are_refused_or_served(
        names in proptest::collection::vec(
            proptest::sample::select(vec![
                "arm", "arm.joints", "hand", "hand.contact", "hand.position", "camera",
                "camera.red", "depth.red", "stereo.blue", "head", "head.joints", "x", "x.joints",
            ]),
            4,
        ),
    ) {
        let text = PEDESTAL
            .replacen("name = \"hand.position\"", &format!("name = \"{}\"", names[0]), 1)
            .replacen("name = \"camera\"", &format!("name = \"{}\"", names[1]), 1)
            .replacen("name = \"head\"", &format!("name = \"{}\"", names[2]), 1)
            .replacen("name = \"hand\"", &format!("name = \"{}\"", names[3]), 1);
        if let Ok(model) = description::parse(&text, PEDESTAL_URDF) {
            let sim = Sim::new(&model, model.default_world(), SimConfig::default()).unwrap();
            proptest::prop_assert!(!sim.resources().resources().is_empty());
        }
    }
}
