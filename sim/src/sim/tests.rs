use super::*;

fn dexter() -> Sim {
    Sim::new(
        RobotKind::Dexter,
        RobotKind::Dexter.default_world(),
        SimConfig::default(),
    )
    .unwrap()
}

#[test]
fn dexter_has_its_resources() {
    let sim = dexter();
    let set = sim.resources();
    let names: Vec<&str> = set.resources().iter().map(|r| r.name.as_str()).collect();
    for n in [
        "right_arm",
        "left_arm",
        "right_hand",
        "left_hand",
        "head",
        "right_arm.joints",
        "right_hand.position",
        "right_hand.contact",
        "left_camera.red",
        "right_camera.blue",
        "stereo.red",
    ] {
        assert!(names.contains(&n), "{n} missing from {names:?}");
    }
    let r = |n: &str| ResourceName::new(n).unwrap();
    assert!(set.maps(&r("right_hand.position"), &r("right_arm")));
    assert!(!set.maps(&r("right_hand.position"), &r("left_arm")));
    assert!(set.maps(&r("left_camera.red"), &r("head")));
}
