use proptest::prelude::*;

use super::*;
use crate::harmonic::{Cell, CellState, GridFrame, HarmonicError, SolverConfig};
use crate::math::{Translation3, UnitQuaternion};

fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::translation(x, y, z)
}

/// A pose near the origin turned off every axis: a box there shows corners, edges and faces
/// in every direction.
fn tilted() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.05, -0.02, 0.01),
        UnitQuaternion::from_euler_angles(0.3, -0.2, 0.7),
    )
}

/// The distance from a point to an axis-aligned box, by hand (independent of parry).
fn box_distance(p: &Point3<f64>, pose: &Isometry3<f64>, half: &Vector3<f64>) -> f64 {
    let local = pose.inverse_transform_point(p);
    let outside = local.coords.abs() - half;
    outside.map(|v| v.max(0.0)).norm()
}

fn one_box(pose: Isometry3<f64>, half: Vector3<f64>) -> World {
    let mut world = World::new();
    world
        .add(Body::obstacle("box", cuboid(half).unwrap(), pose).unwrap())
        .unwrap();
    world
}

fn unit_volume() -> GridFrame {
    GridFrame::volume(Point3::origin(), 0.1, [10, 10, 10]).unwrap()
}

/// Issue 5: a box rasterizes to exactly the cells the rule names.
#[test]
fn a_box_rasterizes_to_the_expected_cells() {
    // Faces at x = 0.38, 0.62; y = 0.42, 0.58; z = 0.4, 0.6. Half a diagonal is 0.0866: the
    // centres 0.35 and 0.65 of each axis are within reach of a face (0.03, 0.07, 0.05), their
    // edges too (0.076, 0.086, 0.058), but not the eight corners (0.091).
    let half = Vector3::new(0.12, 0.08, 0.1);
    let world = one_box(at(0.5, 0.5, 0.5), half);
    let occupancy = world.occupancy(unit_volume(), 0.0).unwrap();
    let dims = occupancy.frame().dims();
    let mut expected = 0;
    for i in 0..dims.len() {
        let [x, y, z] = dims.cell(i).unwrap().coords();
        let inner = |c: usize| (3..=6).contains(&c);
        let corner = |c: usize| c == 3 || c == 6;
        let want = inner(x) && inner(y) && inner(z) && !(corner(x) && corner(y) && corner(z));
        expected += usize::from(want);
        assert_eq!(occupancy.occupied()[i], want, "cell ({x}, {y}, {z})");
    }
    assert_eq!(expected, 56);
    assert_eq!(occupancy.occupied_count(), 56);
}

/// Issue 5: inflation grows the occupied set, and keeps every point of a free cell `margin` away.
#[test]
fn inflation_grows_the_obstacle() {
    let half = Vector3::new(0.12, 0.08, 0.1);
    let pose = at(0.5, 0.5, 0.5);
    let world = one_box(pose, half);
    let bare = world.occupancy(unit_volume(), 0.0).unwrap();
    let margin = 0.1;
    let inflated = world.occupancy(unit_volume(), margin).unwrap();
    assert!(inflated.occupied_count() > bare.occupied_count());
    for (i, (&a, &b)) in bare.occupied().iter().zip(inflated.occupied()).enumerate() {
        assert!(!a || b, "cell {i} was occupied and is no longer");
    }
    // The cell whose centre is 0.13 from the +x face: free bare, occupied inflated.
    assert_eq!(bare.is_occupied(Cell::new(7, 5, 5)), Some(false));
    assert_eq!(inflated.is_occupied(Cell::new(7, 5, 5)), Some(true));
    // Every corner of every free cell is at least the margin from the box.
    let frame = inflated.frame();
    let dims = frame.dims();
    for i in 0..dims.len() {
        if inflated.occupied()[i] {
            continue;
        }
        let centre = frame.centre(dims.cell(i).unwrap()).unwrap();
        for corner in 0..8 {
            let s = |bit: usize| {
                if (corner >> bit) & 1 == 1 {
                    0.05
                } else {
                    -0.05
                }
            };
            let p = centre + Vector3::new(s(0), s(1), s(2));
            assert!(box_distance(&p, &pose, &half) >= margin - 1e-12);
        }
    }
}

proptest! {
    #![proptest_config(crate::test_config(64))]

    /// The rule, against a hand-written box distance, for rotated boxes and random margins.
    #[test]
    fn occupancy_follows_the_rule(
        centre in prop::array::uniform3(0.2f64..0.8),
        half in prop::array::uniform3(0.02f64..0.2),
        axis in prop::array::uniform3(-1.0f64..1.0),
        margin in 0.0f64..0.15,
    ) {
        let pose = Isometry3::from_parts(
            Translation3::from(Vector3::from(centre)),
            UnitQuaternion::from_scaled_axis(Vector3::from(axis)),
        );
        let half = Vector3::from(half);
        let occupancy = one_box(pose, half).occupancy(unit_volume(), margin).unwrap();
        let frame = occupancy.frame();
        let reach = margin + frame.half_diagonal();
        let dims = frame.dims();
        for i in 0..dims.len() {
            let c = frame.centre(dims.cell(i).unwrap()).unwrap();
            let d = box_distance(&c, &pose, &half);
            if (d - reach).abs() > 1e-9 {
                prop_assert_eq!(occupancy.occupied()[i], d < reach, "cell {} at distance {}", i, d);
            }
        }
    }
}

/// Issue 5: a point goal converts to the cell that contains it; outside and inflated goals are
/// refused.
#[test]
fn a_goal_point_converts_to_its_cell() {
    let world = one_box(at(0.5, 0.5, 0.5), Vector3::new(0.1, 0.1, 0.1));
    let occupancy = world.occupancy(unit_volume(), 0.05).unwrap();
    assert_eq!(
        occupancy.goal_cell(&Point3::new(0.17, 0.83, 0.05)).unwrap(),
        Cell::new(1, 8, 0)
    );
    assert_eq!(
        occupancy.goal_cell(&Point3::new(0.0, 0.999, 0.5)).unwrap(),
        Cell::new(0, 9, 5)
    );
    assert!(matches!(
        occupancy.goal_cell(&Point3::new(1.0, 0.5, 0.5)),
        Err(RasterError::GoalOutside { .. })
    ));
    assert!(matches!(
        occupancy.goal_cell(&Point3::new(f64::NAN, 0.5, 0.5)),
        Err(RasterError::GoalOutside { .. })
    ));
    // Outside the box itself, but inside its inflation.
    let err = occupancy
        .goal_cell(&Point3::new(0.63, 0.5, 0.5))
        .unwrap_err();
    assert_eq!(
        err,
        RasterError::GoalInObstacle {
            point: [0.63, 0.5, 0.5],
            cell: Cell::new(6, 5, 5),
            margin: 0.05
        }
    );
    assert!(
        err.to_string()
            .contains("inside an obstacle inflated by 0.05 m"),
        "{err}"
    );
    let grid = occupancy.grid(&[Point3::new(0.15, 0.15, 0.15)]).unwrap();
    assert_eq!(grid.get(Cell::new(1, 1, 1)), Some(CellState::Goal));
    assert_eq!(grid.get(Cell::new(5, 5, 5)), Some(CellState::Obstacle));
    assert_eq!(occupancy.grid(&[]).unwrap_err(), RasterError::NoGoal);
}

#[test]
fn bad_frames_and_margins_are_refused() {
    for cell in [0.0, -0.1, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            GridFrame::volume(Point3::origin(), cell, [2, 2, 2]),
            Err(HarmonicError::InvalidSetting {
                name: "the cell size",
                ..
            })
        ));
    }
    assert!(matches!(
        GridFrame::volume(Point3::origin(), 0.1, [2, 0, 2]),
        Err(HarmonicError::EmptyDimension { .. })
    ));
    assert!(matches!(
        GridFrame::planar([0.0, 0.0], 0.1, [0, 3], [0.0, 1.0]),
        Err(HarmonicError::EmptyDimension { .. })
    ));
    assert!(GridFrame::planar([0.0, 0.0], 0.1, [3, 3], [1.0, 0.0]).is_err());
    assert!(GridFrame::volume(Point3::new(f64::NAN, 0.0, 0.0), 0.1, [2, 2, 2]).is_err());
    let world = one_box(at(0.5, 0.5, 0.5), Vector3::new(0.1, 0.1, 0.1));
    for margin in [f64::NAN, -0.01, f64::INFINITY] {
        let err = world.occupancy(unit_volume(), margin).unwrap_err();
        assert!(matches!(err, RasterError::Margin(_)), "{err}");
    }
}

/// A planar frame projects the slab: what lies above or below it occupies nothing; what crosses
/// it occupies its footprint, inflated.
#[test]
fn planar_frames_project_their_slab() {
    let frame = GridFrame::planar([0.0, 0.0], 0.1, [10, 10], [0.0, 1.0]).unwrap();
    let mut world = World::new();
    let shelf = cuboid(Vector3::new(0.12, 0.12, 0.05)).unwrap();
    world
        .add(Body::obstacle("high_shelf", shelf.clone(), at(0.5, 0.5, 1.5)).unwrap())
        .unwrap();
    assert_eq!(world.occupancy(frame, 0.0).unwrap().occupied_count(), 0);
    // Within the margin of the slab's top: it counts.
    assert!(world.occupancy(frame, 0.5).unwrap().occupied_count() > 0);
    world
        .add(Body::obstacle("table", shelf, at(0.5, 0.5, 0.6)).unwrap())
        .unwrap();
    let occupancy = world.occupancy(frame, 0.0).unwrap();
    // Footprint [0.38, 0.62]^2, reach 0.0707: centres 0.35..0.65, all 16 (corners at 0.042).
    assert_eq!(occupancy.occupied_count(), 16);
    assert_eq!(occupancy.is_occupied(Cell::xy(3, 3)), Some(true));
    assert_eq!(occupancy.is_occupied(Cell::xy(2, 5)), Some(false));
    // A slice at one height sees the same footprint.
    let slice = GridFrame::planar([0.0, 0.0], 0.1, [10, 10], [0.6, 0.6]).unwrap();
    assert_eq!(
        world.occupancy(slice, 0.0).unwrap().occupied(),
        occupancy.occupied()
    );
    // The goal's height does not matter in 2D.
    assert_eq!(
        occupancy.goal_cell(&Point3::new(0.05, 0.95, 7.0)).unwrap(),
        Cell::xy(0, 9)
    );
}

#[test]
fn planning_on_the_world_gives_a_field_that_descends_to_the_goal() {
    let world = one_box(at(0.5, 0.5, 0.5), Vector3::new(0.1, 0.3, 0.3));
    let occupancy = world.occupancy(unit_volume(), 0.02).unwrap();
    let goal = Point3::new(0.85, 0.5, 0.5);
    let field = occupancy.plan(&[goal], &SolverConfig::default()).unwrap();
    let start = Point3::new(0.15, 0.5, 0.5);
    let evaluation = field.evaluate(&start).unwrap();
    assert!(evaluation.phi.is_finite() && evaluation.phi > 0.0);
    let path = field
        .potential()
        .descend(occupancy.frame().cell_of(&start).unwrap())
        .unwrap();
    assert_eq!(path.last(), occupancy.frame().cell_of(&goal).as_ref());
    for cell in &path {
        assert_eq!(occupancy.is_occupied(*cell), Some(false));
    }
}

#[test]
fn bodies_are_checked_and_found() {
    assert!(matches!(
        cuboid(Vector3::new(0.1, 0.0, 0.1)),
        Err(WorldError::Dimension { .. })
    ));
    assert!(ball(f64::NAN).is_err());
    assert!(capsule(0.1, -1.0).is_err());
    assert!(cylinder(f64::INFINITY, 0.1).is_err());
    let b = ball(0.1).unwrap();
    assert!(matches!(
        Body::obstacle("a b", b.clone(), at(0.0, 0.0, 0.0)),
        Err(WorldError::Name(_))
    ));
    assert!(matches!(
        Body::obstacle("rock", b.clone(), at(f64::NAN, 0.0, 0.0)),
        Err(WorldError::Pose { .. })
    ));
    let red = Colour::rgb(1.0, 0.0, 0.0).unwrap();
    let mut world = World::new();
    world
        .add(Body::obstacle("rock", b.clone(), at(1.0, 0.0, 0.0)).unwrap())
        .unwrap();
    world
        .add(Body::object("red_ball", b.clone(), at(2.0, 0.0, 0.0), red).unwrap())
        .unwrap();
    assert_eq!(
        world.add(Body::obstacle("rock", b, at(0.0, 0.0, 0.0)).unwrap()),
        Err(WorldError::Duplicate(ResourceName::new("rock").unwrap()))
    );
    assert_eq!(world.obstacles().count(), 1);
    assert_eq!(world.objects().next().unwrap().colour(), red);
    let err = world.set_pose("ghost", at(0.0, 0.0, 0.0)).unwrap_err();
    assert!(
        err.to_string()
            .contains("no body named `ghost`; the bodies are: rock, red_ball"),
        "{err}"
    );
    assert!(world.set_pose("rock", at(0.0, f64::INFINITY, 0.0)).is_err());
    // Queries: the nearest obstacle ignores objects; a ray meets the first body on its way.
    let (near, d) = world.nearest_obstacle(&Point3::new(2.0, 0.0, 0.0)).unwrap();
    assert_eq!(near.name().as_str(), "rock");
    assert!((d - 0.9).abs() < 1e-12);
    let x = UnitVector3::new_normalize(Vector3::x());
    let hit = world.cast_ray(&Point3::origin(), &x, 10.0).unwrap();
    assert_eq!(hit.body.name().as_str(), "rock");
    assert!((hit.distance - 0.9).abs() < 1e-12);
    assert!((hit.normal - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-9);
    world.set_pose("rock", at(0.0, 1.0, 0.0)).unwrap();
    let hit = world.cast_ray(&Point3::origin(), &x, 10.0).unwrap();
    assert_eq!(hit.body.name().as_str(), "red_ball");
    assert!(world.cast_ray(&Point3::origin(), &x, 1.0).is_none());
    assert!(world.cast_ray(&Point3::origin(), &x, f64::NAN).is_none());
    // A fingertip touching the ball.
    let tip = parry3d_f64::shape::Ball::new(0.01);
    let contacts = world.contacts(&tip, &at(2.0, 0.0, 0.105), 0.001).unwrap();
    assert_eq!(contacts.len(), 1);
    assert_eq!(contacts[0].0.name().as_str(), "red_ball");
    assert!(contacts[0].1.dist < 0.0);
    // What a fingertip feels is the objects only: the rock is not queried.
    let felt = world
        .object_contacts(&tip, &at(2.0, 0.0, 0.105), 0.001)
        .unwrap();
    assert_eq!(felt.len(), 1);
    assert_eq!(felt[0].1.dist, contacts[0].1.dist);
    let on_rock = at(0.0, 1.0, 0.105);
    assert_eq!(world.contacts(&tip, &on_rock, 0.001).unwrap().len(), 1);
    assert!(
        world
            .object_contacts(&tip, &on_rock, 0.001)
            .unwrap()
            .is_empty()
    );
    assert!(
        world
            .contacts(&tip, &at(5.0, 5.0, 5.0), 0.001)
            .unwrap()
            .is_empty()
    );
    assert_eq!(world.remove("rock").unwrap().kind(), BodyKind::Obstacle);
    assert!(world.nearest_obstacle(&Point3::origin()).is_none());
}

#[test]
fn colours_have_hues() {
    assert!(Colour::rgb(1.1, 0.0, 0.0).is_err());
    assert!(Colour::rgb(f64::NAN, 0.0, 0.0).is_err());
    assert_eq!(Colour::GREY.hue(), None);
    assert_eq!(Colour::GREY.saturation(), 0.0);
    for degrees in [0.0, 30.0, 120.0, 200.0, 300.0, 359.0] {
        let c = Colour::from_hue(degrees).unwrap();
        assert!(
            (c.hue().unwrap() - degrees).abs() < 1e-9,
            "{degrees}: {c:?}"
        );
        assert_eq!(c.saturation(), 1.0);
    }
    assert_eq!(
        Colour::from_hue(-240.0).unwrap(),
        Colour::from_hue(120.0).unwrap()
    );
    assert!(Colour::from_hue(f64::NAN).is_err());
}

/// A goal resting on an obstacle (a ball on a table) is planned to the nearest free cell; one
/// deep inside an obstacle or outside the grid is refused.
#[test]
fn a_goal_on_a_table_is_planned_to_the_free_cell_above_it() {
    let mut world = World::new();
    let table = cuboid(Vector3::new(0.5, 0.5, 0.02)).unwrap();
    world
        .add(Body::obstacle("table", table, Isometry3::translation(0.0, 0.0, 0.68)).unwrap())
        .unwrap();
    let block = cuboid(Vector3::new(0.15, 0.15, 0.15)).unwrap();
    world
        .add(Body::obstacle("block", block, Isometry3::translation(0.3, 0.3, 0.9)).unwrap())
        .unwrap();
    let frame = GridFrame::volume(Point3::new(-0.6, -0.6, 0.5), 0.04, [30, 30, 15]).unwrap();
    let occupancy = world.occupancy(frame, 0.02).unwrap();
    // A 3.5 cm ball resting on the top (z = 0.70): its centre's cell is within the margin.
    let ball = Point3::new(0.01, 0.01, 0.735);
    let own = frame.cell_of(&ball).unwrap();
    assert_eq!(occupancy.is_occupied(own), Some(true));
    let goal = occupancy.goal_near(&ball).unwrap();
    assert_eq!(occupancy.is_occupied(goal), Some(false));
    let centre = frame.centre(goal).unwrap();
    assert!(centre.z > ball.z, "{centre} is above the ball");
    assert!((centre - ball).norm() < 0.02 + 2.0 * frame.half_diagonal());
    let field = crate::world::FieldPlanner::default()
        .field(&std::sync::Arc::new(occupancy.clone()), &ball)
        .map(|f| f.evaluate(&centre).unwrap().phi)
        .unwrap();
    assert_eq!(field, 0.0, "the goal cell has phi 0");
    for (point, outside) in [
        (Point3::new(0.3, 0.3, 0.9), false),
        (Point3::new(3.0, 0.0, 0.74), true),
    ] {
        let err = occupancy.goal_near(&point).unwrap_err();
        assert_eq!(
            matches!(err, RasterError::GoalOutside { .. }),
            outside,
            "{point}: {err}"
        );
    }
}

/// An occupancy sent cell by cell is refused with the wrong count or a bad margin.
#[test]
fn an_occupancy_from_cells_is_checked() {
    let frame = GridFrame::volume(Point3::origin(), 0.1, [2, 2, 2]).unwrap();
    assert!(Occupancy::from_cells(frame, 0.0, vec![false; 8]).is_ok());
    assert!(Occupancy::from_cells(frame, 0.0, vec![false; 7]).is_err());
    assert!(Occupancy::from_cells(frame, -1.0, vec![false; 8]).is_err());
    assert!(Occupancy::from_cells(frame, f64::NAN, vec![false; 8]).is_err());
}

/// A robot link's capsule in a table: how deep, where, and which way is deeper; a bad capsule
/// is refused; one above the table, or in an object, touches nothing.
#[test]
fn a_segment_in_an_obstacle_says_how_deep_and_which_way_is_deeper() {
    let mut world = World::new();
    let top = cuboid(Vector3::new(0.5, 0.5, 0.02)).unwrap();
    world
        .add(Body::obstacle("table", top, Isometry3::translation(0.0, 0.0, 0.68)).unwrap())
        .unwrap();
    world
        .add(
            Body::object(
                "ball",
                ball(0.05).unwrap(),
                Isometry3::translation(0.0, 0.3, 0.8),
                Colour::rgb(0.9, 0.1, 0.1).unwrap(),
            )
            .unwrap(),
        )
        .unwrap();
    let at =
        |z: f64| Segment::new(&Point3::new(-0.2, 0.0, z), &Point3::new(0.2, 0.0, z), 0.04).unwrap();
    // The table's top is at 0.70: a capsule of radius 0.04 along z = 0.72 is 2 cm in.
    let p = at(0.72).deepest(&world).unwrap();
    assert_eq!(p.body.name().as_str(), "table");
    assert!((p.depth - 0.02).abs() < 1e-9, "{}", p.depth);
    assert!(
        (p.normal - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9,
        "{}",
        p.normal
    );
    let deeper = at(0.72 - 1e-3).penetration(&world).unwrap().1;
    assert!(deeper > p.depth);
    assert!(at(0.75).penetration(&world).is_none(), "above the table");
    // Through the ball (an object): nothing.
    let through = Segment::new(
        &Point3::new(0.0, 0.2, 0.8),
        &Point3::new(0.0, 0.4, 0.8),
        0.01,
    );
    assert!(through.unwrap().penetration(&world).is_none());
    let origin = Point3::origin();
    for radius in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(Segment::new(&origin, &origin, radius).is_none(), "{radius}");
    }
    let nan = Point3::new(f64::NAN, 0.0, 0.0);
    assert!(Segment::new(&nan, &origin, 0.1).is_none());
    // A ray from above meets the capsule's top.
    let down = UnitVector3::new_normalize(Vector3::new(0.0, 0.0, -1.0));
    let hit = at(0.75)
        .cast_ray(&Point3::new(0.0, 0.0, 1.0), &down, 1.0)
        .unwrap();
    assert!((hit - 0.21).abs() < 1e-9, "{hit}");
    assert!(at(0.75).contains(&Point3::new(0.1, 0.0, 0.76)));
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 256,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5E6),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// A contact query finds what parry's finds body by body: skipping a body whose bounding
    /// sphere is beyond the prediction loses nothing, near a box's corners, edges and faces.
    #[test]
    fn object_contacts_are_parrys_body_by_body(
        centre in proptest::array::uniform3(-0.8f64..0.8),
        radius in 0.005f64..0.05,
        prediction in 0.0f64..0.2,
        half in proptest::array::uniform3(0.02f64..0.3),
    ) {
        let mut world = World::new();
        let block = cuboid(Vector3::from(half)).unwrap();
        let red = Colour::rgb(1.0, 0.0, 0.0).unwrap();
        world.add(Body::object("block", block, tilted(), red).unwrap()).unwrap();
        let sphere = ball(half[0]).unwrap();
        world.add(Body::object("ball", sphere, at(-0.3, 0.2, 0.1), red).unwrap()).unwrap();
        let tip = ball(radius).unwrap();
        let pose = at(centre[0], centre[1], centre[2]);
        let found = world.object_contacts(tip.as_ref(), &pose, prediction).unwrap();
        let mut want = Vec::new();
        for body in world.objects() {
            let exact = query::contact(&pose, tip.as_ref(), body.pose(), body.shape().as_ref(), prediction);
            if let Some(c) = exact.unwrap() {
                want.push((body.name().to_string(), c.dist.to_bits()));
            }
        }
        let got: Vec<_> = found.iter().map(|(b, c)| (b.name().to_string(), c.dist.to_bits())).collect();
        prop_assert_eq!(got, want);
    }

    /// The search along a segment in a convex body agrees with parry's contact query.
    #[test]
    fn a_segments_depth_in_a_box_is_parrys(
        a in proptest::array::uniform3(-0.6f64..0.6),
        b in proptest::array::uniform3(-0.6f64..0.6),
        radius in 0.01f64..0.1,
        half in proptest::array::uniform3(0.05f64..0.4),
    ) {
        let mut world = World::new();
        let shape = cuboid(Vector3::from(half)).unwrap();
        let pose = tilted();
        world.add(Body::obstacle("box", shape.clone(), pose).unwrap()).unwrap();
        let (a, b) = (Point3::from(a), Point3::from(b));
        let segment = Segment::new(&a, &b, radius).unwrap();
        let body = &world.bodies()[0];
        let parry = query::contact(
            &Isometry3::identity(),
            &segment.capsule,
            &pose,
            shape.as_ref(),
            0.0,
        )
        .unwrap()
        .filter(|c| c.dist < 0.0)
        .map(|c| -c.dist);
        match segment.convex_penetration(body) {
            Some(None) => prop_assert!(parry.is_none_or(|d| d < 1e-6), "{parry:?}"),
            // With the segment itself outside the box the depth is parry's, the capsule's
            // surface dipping in; with the segment inside, it is its deepest point's depth
            // (parry's is the translation that would part them, larger for a segment through
            // the box): both say it is in.
            Some(Some(p)) if p.depth < radius => {
                let want = parry.unwrap_or(0.0);
                prop_assert!((p.depth - want).abs() < 1e-6, "{} vs {want}", p.depth);
                prop_assert!((p.normal.norm() - 1.0).abs() < 1e-9);
            }
            Some(Some(_)) => prop_assert!(parry.is_some()),
            None => {}
        }
    }
}
