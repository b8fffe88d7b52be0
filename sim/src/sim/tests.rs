use super::*;
use cb_services::ResourceSet;
use cb_services::math::Vector3;

fn dexter() -> Sim {
    Sim::new(
        &Model::dexter(),
        Model::dexter().default_world(),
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

/// Where Dexter's left camera is.
fn left_camera(sim: &Sim) -> Vector3<f64> {
    let camera = sim
        .sensors
        .iter()
        .find_map(|s| match s.source {
            Source::Camera { frame, .. } if s.name.as_str() == "left_camera.red" => Some(frame),
            _ => None,
        })
        .unwrap();
    *sim.frames[camera].kin.position()
}

fn r(n: &str) -> ResourceName {
    ResourceName::new(n).unwrap()
}

#[test]
fn an_effector_without_commands_holds_after_the_watchdog() {
    let mut sim = dexter();
    let head = r("head");
    sim.command(&head, &[0.5, 0.5]).unwrap();
    sim.step(20); // 0.1 s: moving
    let status = sim.effector(&head).unwrap();
    assert!(!status.holding);
    assert!(status.position[0] > 0.1 && status.position[0] < 0.5);
    sim.step(100); // past the 0.5 s watchdog: holds where it was
    let held = sim.effector(&head).unwrap();
    assert!(held.holding);
    assert_eq!(held.target, held.position);
    let before = held.position.clone();
    sim.step(50);
    assert_eq!(sim.effector(&head).unwrap().position, before);
}

#[test]
fn commands_are_checked_and_clamped() {
    let mut sim = dexter();
    let head = r("head");
    let err = sim.command(&head, &[0.1]).unwrap_err();
    assert!(
        matches!(
            err,
            CommandError::Dimension {
                expected: 2,
                got: 1,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("2 joints, got 1"), "{err}");
    let err = sim.command(&head, &[0.1, f64::NAN]).unwrap_err();
    assert!(
        matches!(err, CommandError::NotFinite { index: 1, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("not finite"), "{err}");
    assert!(matches!(
        sim.command(&r("tail"), &[0.0]).unwrap_err(),
        CommandError::NoEffector(_)
    ));
    sim.command(&head, &[10.0, 0.0]).unwrap();
    assert_eq!(sim.effector(&head).unwrap().target[0], 2.5);
}

#[test]
fn bad_settings_are_refused() {
    for config in [
        SimConfig {
            dt: 0.0,
            ..SimConfig::default()
        },
        SimConfig {
            watchdog: f64::NAN,
            ..SimConfig::default()
        },
        SimConfig {
            camera_noise: -1.0,
            ..SimConfig::default()
        },
    ] {
        let err = Sim::new(&Model::dexter(), World::new(), config).unwrap_err();
        assert!(matches!(err, SimError::Config(_)), "{err}");
    }
}

#[test]
fn a_seed_makes_a_run_repeat_bit_for_bit() {
    let run = |seed| {
        let config = SimConfig {
            seed,
            ..SimConfig::default()
        };
        let mut sim = Sim::new(&Model::dexter(), Model::dexter().default_world(), config).unwrap();
        sim.place("head", &[-0.35, 0.95]).unwrap();
        sim.command(&r("right_arm"), &[0.1; 7]).unwrap();
        sim.step(40);
        ["right_arm.joints", "left_camera.red", "stereo.red"].map(|s| {
            sim.reading(s)
                .unwrap()
                .value
                .clone()
                .unwrap()
                .values()
                .to_vec()
        })
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7), run(8));
}

#[test]
fn cameras_see_only_what_is_in_view_and_unoccluded() {
    let mut sim = dexter();
    assert!(
        sim.reading("left_camera.red").unwrap().value.is_none(),
        "out of view at home"
    );
    sim.place("head", &[-0.35, 0.95]).unwrap();
    assert!(sim.reading("left_camera.red").unwrap().value.is_some());
    // A screen between the head and the ball hides it.
    let ball = sim
        .world()
        .get("red_ball")
        .unwrap()
        .pose()
        .translation
        .vector;
    let c = left_camera(&sim);
    let mid = (c + ball) * 0.5;
    let screen = world::Body::obstacle(
        "screen",
        world::cuboid(Vector3::new(0.1, 0.1, 0.1)).unwrap(),
        cb_services::math::Isometry3::translation(mid.x, mid.y, mid.z),
    )
    .unwrap();
    sim.world_mut().add(screen).unwrap();
    sim.step(1);
    assert!(
        sim.reading("left_camera.red").unwrap().value.is_none(),
        "occluded"
    );
    assert!(sim.reading("stereo.red").unwrap().value.is_none());
}

#[test]
fn camera_jacobians_match_finite_differences() {
    let mut sim = Sim::new(
        &Model::dexter(),
        Model::dexter().default_world(),
        SimConfig {
            camera_noise: 0.0,
            encoder_noise: 0.0,
            ..SimConfig::default()
        },
    )
    .unwrap();
    let q = [-0.3, 0.9];
    sim.place("head", &q).unwrap();
    let read = |sim: &Sim| sim.reading("left_camera.red").unwrap().clone();
    let at = read(&sim);
    let j = &at.jacobians[0].1;
    let h = 1e-6;
    for k in 0..2 {
        let mut qk = q;
        qk[k] += h;
        sim.place("head", &qk).unwrap();
        let moved = read(&sim).value.unwrap();
        for row in 0..2 {
            let fd = (moved.values()[row] - at.value.as_ref().unwrap().values()[row]) / h;
            assert!(
                (fd - j[(row, k)]).abs() < 1e-4,
                "d{row}/dq{k}: {fd} vs {}",
                j[(row, k)]
            );
        }
    }
}

#[test]
fn ubot5_drives_its_base_and_sees_with_one_camera() {
    let mut sim = Sim::new(
        &Model::ubot5(),
        Model::ubot5().default_world(),
        SimConfig::default(),
    )
    .unwrap();
    let set = sim.resources();
    assert!(set.maps(&r("right_hand.position"), &r("base")));
    assert!(set.maps(&r("right_hand.position"), &r("right_arm")));
    assert!(set.maps(&r("camera.red"), &r("base")));
    sim.command(&r("base"), &[1.0, 0.0, 0.0]).unwrap();
    sim.step(20); // 0.1 s at most 0.5 m/s
    let x = sim.effector(&r("base")).unwrap().position[0];
    assert!(x > 0.0 && x <= 0.05 + 1e-12, "{x}");
}

/// Issue 15, item 3: the hands plan on one grid covering their homes and the placement region,
/// the table on it; a ball placed anew leaves it as it is, an obstacle moved rasterizes it again.
#[test]
fn the_planning_grid_covers_the_hands_and_follows_the_obstacles() {
    let mut sim = dexter();
    let grid = Arc::clone(sim.occupancy("right_hand.position").unwrap());
    assert!(Arc::ptr_eq(
        &grid,
        sim.occupancy("left_hand.position").unwrap()
    ));
    assert!(sim.occupancy("right_arm.joints").is_none());
    assert!(sim.occupancy("stereo.red").is_none());
    for hand in ["right_hand.position", "left_hand.position"] {
        let v = sim.reading(hand).unwrap().value.clone().unwrap();
        let p = Point3::new(v.values()[0], v.values()[1], v.values()[2]);
        let cell = grid.frame().cell_of(&p).expect("the hand is on the grid");
        assert_eq!(grid.is_occupied(cell), Some(false), "{hand} at {p}");
    }
    let under_table = Point3::new(0.7, 0.0, 0.68);
    let cell = grid.frame().cell_of(&under_table).unwrap();
    assert_eq!(
        grid.is_occupied(cell),
        Some(true),
        "the table occupies its cells"
    );
    sim.world_mut()
        .set_pose("red_ball", Isometry3::translation(0.6, 0.1, 0.74))
        .unwrap();
    sim.step(1);
    assert!(Arc::ptr_eq(
        &grid,
        sim.occupancy("right_hand.position").unwrap()
    ));
    sim.world_mut()
        .set_pose("post", Isometry3::translation(0.6, 0.3, 0.9))
        .unwrap();
    sim.step(1);
    let moved = sim.occupancy("right_hand.position").unwrap();
    assert!(!Arc::ptr_eq(&grid, moved));
    let post = moved.frame().cell_of(&Point3::new(0.6, 0.3, 0.9)).unwrap();
    assert_eq!(moved.is_occupied(post), Some(true));
    assert_eq!(grid.is_occupied(post), Some(false));
}

/// Hooke's law takes Dexter's right hand toward `goal` for `seconds`; after each cycle `each`
/// sees the simulation.
fn reach_for(sim: &mut Sim, goal: [f64; 3], seconds: f64, mut each: impl FnMut(&Sim)) {
    use cb_actors::law::Snapshot;
    use cb_services::{BoundLaw, Resource, Signal};
    let all = sim.resources();
    let mut set = ResourceSet::new();
    for n in ["right_hand.position", "right_arm"] {
        set.add(all.get(&r(n)).unwrap().clone()).unwrap();
    }
    set.declare_jacobian(&r("right_hand.position"), &r("right_arm"))
        .unwrap();
    set.add(Resource::new(
        r("goal"),
        Role::Reference,
        SignalType::Position,
    ))
    .unwrap();
    let law = cb_actors::syntax::parse("hooke(right_hand.position, goal, right_arm)").unwrap();
    let mut law = BoundLaw::bind(law, &set).unwrap();
    let goal = Signal::position(&Vector3::from(goal)).unwrap();
    let steps = 2;
    let dt = sim.config().dt * steps as f64;
    for _ in 0..(seconds / dt).ceil() as usize {
        let mut snapshot = Snapshot::of_robot(sim, &set);
        snapshot.insert_signal(r("goal"), goal.clone());
        for c in &law.step(&snapshot, dt).unwrap().commands {
            sim.command(&c.effector, &c.position).unwrap();
        }
        sim.step(steps);
        each(sim);
    }
}

/// The deepest any of `sim`'s solids would be in an obstacle with its arms at `of`'s joints.
fn solid_depth(of: &Sim) -> f64 {
    let model = Model::dexter_solid_arms();
    let mut probe = Sim::new(&model, of.world().clone(), SimConfig::default()).unwrap();
    for arm in ["right_arm", "left_arm"] {
        probe.place(arm, &of.joints_of(arm).unwrap()).unwrap();
    }
    (0..probe.solids.len())
        .map(|s| probe.depth(s))
        .fold(0.0, f64::max)
}

/// Issue 15, item 5: Dexter's solid forearm, its hand sent by Hooke's law to a point just above
/// the table's far side, meets the table's edge and slides along it, never into it, sensing the
/// push on `right_arm.collision`; the same law on arms that are not solid puts the forearm
/// centimetres into the table. Sent home again, it gets there. Deterministic.
#[test]
fn a_solid_forearm_stops_at_the_table_slides_along_it_and_senses_it() {
    let goal = [0.75, -0.25, 0.715];
    let mut plain = dexter();
    reach_for(&mut plain, goal, 3.0, |_| {});
    let through = solid_depth(&plain);
    assert!(
        through > 0.01,
        "the arm that is not solid goes {through} m in"
    );
    let run = || {
        let model = Model::dexter_solid_arms();
        let mut sim = Sim::new(&model, model.default_world(), SimConfig::default()).unwrap();
        let (mut deepest, mut pushed, mut shown) = (0.0f64, 0.0f64, false);
        reach_for(&mut sim, goal, 3.0, |sim| {
            deepest = deepest.max(
                (0..sim.solids.len())
                    .map(|s| sim.depth(s))
                    .fold(0.0, f64::max),
            );
            let forces = sim
                .reading("right_arm.collision")
                .unwrap()
                .value
                .clone()
                .unwrap();
            pushed = pushed.max(forces.values().iter().copied().fold(0.0, f64::max));
            let solids = sim.scene().unwrap().solids;
            assert_eq!(solids.len(), 4, "both arms' upper arms and forearms");
            shown |= solids
                .iter()
                .any(|s| s.pressing && s.effector == "right_arm" && s.radius == 0.04);
        });
        assert!(shown, "the scene shows the forearm pressing");
        (sim, deepest, pushed)
    };
    let (mut sim, deepest, pushed) = run();
    assert!(deepest <= 1e-6, "the solid forearm went {deepest} m in");
    assert!(pushed > 0.0, "the push into the table is sensed");
    let hand = sim
        .reading("right_hand.position")
        .unwrap()
        .value
        .clone()
        .unwrap();
    let miss = (Vector3::from_column_slice(hand.values()) - Vector3::from(goal)).norm();
    let (again, ..) = run();
    assert_eq!(
        again.joints_of("right_arm").unwrap(),
        sim.joints_of("right_arm").unwrap(),
        "the same run, bit for bit"
    );
    assert!(
        miss > 0.05,
        "the table's edge keeps the hand from the goal ({miss} m)"
    );
    let home = vec![0.0; 7];
    for _ in 0..400 {
        sim.command(&r("right_arm"), &home).unwrap();
        sim.step(1);
    }
    let back = sim.joints_of("right_arm").unwrap();
    assert!(back.iter().all(|q| q.abs() < 1e-3), "{back:?}");
}

/// Issue 15, item 5: a solid forearm hides a ball behind it from the camera (the arm that is not
/// solid does not), and a ball only partly behind it is still seen.
#[test]
fn a_solid_forearm_hides_the_ball_behind_it() {
    let model = Model::dexter_solid_arms();
    let mut sim = Sim::new(&model, model.default_world(), SimConfig::default()).unwrap();
    reach_for(&mut sim, [0.7, 0.0, 1.45], 3.0, |_| {});
    let c = left_camera(&sim);
    let forearm = sim.segment(1).unwrap();
    // A point on the forearm near the wrist (its other end is out of view).
    let (elbow, wrist) = (
        sim.frames[sim.solids[1].from].kin.position(),
        sim.frames[sim.solids[1].to].kin.position(),
    );
    let m = elbow + (wrist - elbow) * 0.8;
    assert!(forearm.contains(&Point3::from(m)));
    let seen = |behind: Vector3<f64>, solid: bool| {
        let mut s = if solid { sim.clone() } else { dexter() };
        if !solid {
            s.place("right_arm", &sim.joints_of("right_arm").unwrap())
                .unwrap();
        }
        let at = c + (m - c) * 2.0 + behind;
        s.world_mut()
            .set_pose("red_ball", Isometry3::translation(at.x, at.y, at.z))
            .unwrap();
        s.step(1);
        s.reading("left_camera.red").unwrap().value.is_some()
    };
    let centre = Vector3::zeros();
    assert!(seen(centre, false), "in view of the camera");
    assert!(!seen(centre, true), "hidden by the forearm");
    // Far enough to the side that only part of the ball is behind the forearm.
    let side = (m - c).cross(&Vector3::z()).normalize() * 0.1;
    assert!(seen(side, true), "partly hidden is still seen");
}

/// A hue's name is the nearest named hue's, as `rem_euclid` gives the distance round the
/// circle, for every hue in [0, 360) and a few outside.
#[test]
fn a_hue_is_named_as_the_circular_distance_says() {
    let by_rem_euclid = |degrees: f64| {
        let d = |h: f64| {
            let x = (degrees - h).rem_euclid(360.0);
            x.min(360.0 - x)
        };
        HUES.iter()
            .min_by(|a, b| d(a.1).total_cmp(&d(b.1)))
            .map(|(n, _)| *n)
            .unwrap()
    };
    let mut degrees: Vec<f64> = (0..3600).map(|k| f64::from(k) * 0.1).collect();
    degrees.extend(HUES.iter().map(|h| h.1));
    degrees.extend([-0.0, 359.999_999_999, -30.0, 725.0, -725.0]);
    for d in degrees {
        assert_eq!(hue_name(d), by_rem_euclid(d), "{d}");
    }
    assert_eq!(hue_name(0.0), "red");
}

/// What a camera saw is kept from step to step only while it is what the camera would see
/// afresh: as the head turns, the arm moves, and the ball and an obstacle are moved.
#[test]
fn kept_sights_are_what_the_cameras_see_afresh() {
    let model = Model::dexter();
    let mut sim = Sim::new(&model, model.default_world(), SimConfig::default()).unwrap();
    assert!(
        sim.solids.is_empty(),
        "the built-in Dexter has no solid parts"
    );
    let arm = ResourceName::new("right_arm").unwrap();
    let mut seen = 0;
    for k in 0..16 {
        if k % 4 == 1 {
            let head = if k % 8 == 1 {
                [1.2, 0.0]
            } else {
                [-0.35, 0.95]
            };
            sim.place("head", &head).unwrap();
        }
        if k % 5 == 3 {
            let y = if k % 2 == 0 { 0.1 } else { -0.2 };
            sim.world_mut()
                .set_pose("red_ball", Isometry3::translation(0.6, y, 0.74))
                .unwrap();
        }
        if k == 9 {
            // Between the cameras and the ball.
            sim.world_mut()
                .set_pose("post", Isometry3::translation(0.35, -0.1, 1.0))
                .unwrap();
        }
        let q = if k % 2 == 0 { [0.4; 7] } else { [-0.3; 7] };
        sim.command(&arm, &q).unwrap();
        sim.step(3);
        assert!(!sim.sights.is_empty(), "the cameras looked");
        for s in &sim.sights {
            assert_eq!(s.point, sim.sees(s.frame, s.hue), "{} at k = {k}", s.hue);
            seen += usize::from(s.point.is_some());
        }
    }
    assert!(seen > 0, "the ball was in view");
}

/// Each step's readings are written into the step before's: the same, bit for bit, as
/// readings made afresh, as the arm moves, the ball comes into view and leaves it, and the
/// solid arm's collision forces change (no noise, so a reading can be made again).
#[test]
fn readings_written_in_place_are_those_made_afresh() {
    let model = Model::dexter_solid_arms();
    let quiet = SimConfig {
        encoder_noise: 0.0,
        camera_noise: 0.0,
        ..SimConfig::default()
    };
    let mut sim = Sim::new(&model, model.default_world(), quiet).unwrap();
    let arm = ResourceName::new("right_arm").unwrap();
    let mut checked = 0;
    for k in 0..12 {
        let head = if k % 3 == 2 {
            [1.2, 0.0]
        } else {
            [-0.35, 0.95]
        };
        sim.place("head", &head).unwrap();
        let q = if k % 2 == 0 { [0.4; 7] } else { [-0.3; 7] };
        sim.command(&arm, &q).unwrap();
        sim.step(25);
        for i in 0..sim.sensors.len() {
            let mut fresh = Sensed {
                value: None,
                jacobians: Vec::new(),
            };
            sim.seen.clear();
            sim.read_into(i, &mut fresh);
            assert_eq!(fresh, sim.readings[i], "{} at k = {k}", sim.sensors[i].name);
            checked += usize::from(fresh.value.is_some());
        }
    }
    assert!(checked > 0);
}

#[test]
fn a_reading_is_the_same_whether_or_not_the_steps_before_it_were_read() {
    let model = Model::dexter();
    let mut once = Sim::new(&model, model.default_world(), SimConfig::default()).unwrap();
    let mut each = once.clone();
    let arm = ResourceName::new("right_arm").unwrap();
    let joints = ResourceName::new("right_arm.joints").unwrap();
    let mut last = None;
    for k in 0..40 {
        let q = if k % 10 < 5 { [0.4; 7] } else { [-0.3; 7] };
        once.command(&arm, &q).unwrap();
        each.command(&arm, &q).unwrap();
        once.step(2);
        each.step(1);
        each.step(1);
        assert_eq!(once.readings, each.readings, "after step {}", once.steps());
        // The noise is drawn afresh at every step: the arm at rest reads differently.
        let reading = once.sense(&joints).unwrap().value;
        assert_ne!(Some(&reading), last.as_ref(), "after step {}", once.steps());
        last = Some(reading);
    }
}

/// A snapshot read into the last cycle's is the one read afresh, as readings come and go (the
/// head turns from the ball and back) and the arm moves.
#[test]
fn a_snapshot_read_in_place_is_the_one_read_afresh() {
    use cb_actors::law::Snapshot;
    use cb_services::Plant;
    let model = Model::dexter();
    let mut sim = Sim::new(&model, model.default_world(), SimConfig::default()).unwrap();
    let all = sim.resources();
    let names: Vec<ResourceName> = all.resources().iter().map(|r| r.name.clone()).collect();
    let effectors: Vec<ResourceName> = all
        .resources()
        .iter()
        .filter(|r| r.role == Role::Effector)
        .map(|r| r.name.clone())
        .collect();
    let arm = r("right_arm");
    let mut kept = Snapshot::default();
    let (mut present, mut absent) = (0, 0);
    for k in 0..40 {
        let head = if k % 7 < 3 { [1.2, 0.0] } else { [-0.35, 0.95] };
        sim.place("head", &head).unwrap();
        let q = if k % 10 < 5 { [0.4; 7] } else { [-0.3; 7] };
        sim.command(&arm, &q).unwrap();
        sim.step(2);
        kept.read_robot(&sim, &all);
        let fresh = Snapshot::of_robot(&sim, &all);
        for n in &names {
            assert_eq!(kept.signal(n), fresh.signal(n), "`{n}` at k = {k}");
            if fresh.signal(n).is_some() {
                present += 1;
            } else {
                absent += 1;
            }
            for e in &effectors {
                let (a, b) = (kept.jacobian(n, e), fresh.jacobian(n, e));
                assert_eq!(
                    a.map(|j| j.into_owned()),
                    b.map(|j| j.into_owned()),
                    "d`{n}`/d`{e}` at k = {k}"
                );
            }
        }
        for e in &effectors {
            let (a, b) = (kept.effector(e).unwrap(), fresh.effector(e).unwrap());
            assert_eq!((a.position, a.ranges), (b.position, b.ranges), "`{e}`");
            assert_eq!(kept.chain(e).is_some(), fresh.chain(e).is_some());
        }
        for n in &names {
            assert_eq!(kept.occupancy(n).is_some(), fresh.occupancy(n).is_some());
        }
    }
    assert!(present > 0 && absent > 0, "readings came and went");
}
