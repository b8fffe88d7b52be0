use proptest::prelude::*;

use super::*;

const PANDA: &str = include_str!("../../../models/panda.urdf");
const MIXED: &str = include_str!("../../../models/mixed.urdf");

fn panda() -> Chain {
    RobotModel::from_urdf_str(PANDA)
        .unwrap()
        .chain("panda_hand")
        .unwrap()
}

fn mixed(tip: &str) -> Chain {
    RobotModel::from_urdf_str(MIXED)
        .unwrap()
        .chain(tip)
        .unwrap()
}

/// The same chain computed by the `k` crate: tip pose and Jacobian.
fn reference(file: &str, tip: &str, q: &[f64]) -> (Isometry3<f64>, DMatrix<f64>) {
    let path = format!("{}/../models/{file}", env!("CARGO_MANIFEST_DIR"));
    let chain = k::Chain::<f64>::from_urdf_file(path).unwrap();
    let end = chain.find_link(tip).unwrap();
    let serial = k::SerialChain::from_end(end);
    serial.set_joint_positions(q).unwrap();
    serial.update_transforms();
    let t = serial.end_transform();
    let j = k::jacobian(&serial);
    // k builds on another nalgebra version: move the numbers over by hand.
    let iso = Isometry3::from_parts(
        Translation3::new(t.translation.x, t.translation.y, t.translation.z),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            t.rotation.w,
            t.rotation.i,
            t.rotation.j,
            t.rotation.k,
        )),
    );
    (
        iso,
        DMatrix::from_fn(j.nrows(), j.ncols(), |r, c| j[(r, c)]),
    )
}

use crate::math::{Translation3, UnitQuaternion};

fn q_strategy(chain: &Chain) -> impl Strategy<Value = Vec<f64>> + use<> {
    let ranges: Vec<(f64, f64)> = chain
        .joints()
        .iter()
        .map(|j| {
            let r = j.range;
            if r.is_bounded() {
                (r.lower(), r.upper())
            } else {
                (-3.0, 3.0)
            }
        })
        .collect();
    ranges
        .into_iter()
        .map(|(lo, hi)| lo..=hi)
        .collect::<Vec<_>>()
}

proptest! {
    #![proptest_config(crate::test_config(64))]

    #[test]
    fn panda_matches_the_k_crate(q in q_strategy(&panda())) {
        check_against_k("panda.urdf", "panda_hand", &panda(), &q);
    }

    #[test]
    fn mixed_matches_the_k_crate(q in q_strategy(&mixed("tool"))) {
        check_against_k("mixed.urdf", "tool", &mixed("tool"), &q);
    }

    #[test]
    fn a_mounted_chain_is_the_chain_moved_by_its_mount(
        q in q_strategy(&mixed("tool")),
        xyz in prop::array::uniform3(-2.0..2.0f64),
        rpy in prop::array::uniform3(-3.0..3.0f64),
    ) {
        let mount = Isometry3::from_parts(
            Translation3::new(xyz[0], xyz[1], xyz[2]),
            UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
        );
        for chain in [mixed("tool"), panda()] {
            let q: Vec<f64> = q.iter().cycle().take(chain.dof()).copied().collect();
            let (here, there) = (chain.forward(&q).unwrap(), chain.mounted(&mount).forward(&q).unwrap());
            let moved = mount * here;
            prop_assert!((there.translation.vector - moved.translation.vector).norm() < 1e-9);
            prop_assert!(there.rotation.angle_to(&moved.rotation) < 1e-9);
            let (j, jm) = (chain.jacobian(&q).unwrap(), chain.mounted(&mount).jacobian(&q).unwrap());
            let r = mount.rotation.to_rotation_matrix();
            for c in 0..chain.dof() {
                let lin = r * j.fixed_view::<3, 1>(0, c).into_owned();
                let ang = r * j.fixed_view::<3, 1>(3, c).into_owned();
                prop_assert!((jm.fixed_view::<3, 1>(0, c) - lin).norm() < 1e-9);
                prop_assert!((jm.fixed_view::<3, 1>(3, c) - ang).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences(q in q_strategy(&panda())) {
        check_finite_differences(&panda(), &q);
    }

    #[test]
    fn mixed_jacobian_matches_finite_differences(q in q_strategy(&mixed("tool"))) {
        check_finite_differences(&mixed("tool"), &q);
    }

    #[test]
    fn jacobian_derivatives_match_finite_differences(q in q_strategy(&mixed("tool"))) {
        for chain in [mixed("tool"), panda()] {
            let q: Vec<f64> = q.iter().cycle().take(chain.dof()).copied().collect();
            let mut k = Kinematics::new(chain.dof());
            chain.compute(&q, &mut k).unwrap();
            let derivs = chain.jacobian_derivatives(&k);
            for (i, d) in derivs.iter().enumerate() {
                let h = 1e-6;
                let mut qp = q.clone();
                qp[i] += h;
                let mut qm = q.clone();
                qm[i] -= h;
                let fd = (chain.jacobian(&qp).unwrap() - chain.jacobian(&qm).unwrap()) / (2.0 * h);
                prop_assert!((d - &fd).abs().max() < 1e-6, "joint {i}: {d} vs {fd}");
            }
        }
    }

    #[test]
    fn manipulability_gradient_matches_finite_differences(q in q_strategy(&panda())) {
        let chain = panda();
        for rows in [ManipulabilityRows::Position, ManipulabilityRows::Full] {
            let (w, grad) = chain.manipulability(&q, rows).unwrap();
            let m = if rows == ManipulabilityRows::Position { 3 } else { 6 };
            let j = chain.jacobian(&q).unwrap();
            let j = DMatrix::from_fn(m, 7, |r, c| j[(r, c)]);
            let det = (&j * j.transpose()).determinant().max(0.0);
            prop_assert!((w - det.sqrt()).abs() < 1e-9 * (1.0 + w), "w = {w}, sqrt(det) = {}", det.sqrt());
            let h = 1e-6;
            for i in 0..chain.dof() {
                let mut qp = q.clone();
                qp[i] += h;
                let mut qm = q.clone();
                qm[i] -= h;
                let fd = (chain.manipulability(&qp, rows).unwrap().0 - chain.manipulability(&qm, rows).unwrap().0) / (2.0 * h);
                prop_assert!((grad[i] - fd).abs() < 1e-6 * (1.0 + fd.abs()), "{rows:?} joint {i}: {} vs {fd}", grad[i]);
            }
        }
    }
}

fn check_against_k(file: &str, tip: &str, chain: &Chain, q: &[f64]) {
    let (pose, j) = reference(file, tip, q);
    let ours = chain.forward(q).unwrap();
    assert!((ours.translation.vector - pose.translation.vector).norm() < 1e-9);
    assert!(ours.rotation.angle_to(&pose.rotation) < 1e-9);
    let jac = chain.jacobian(q).unwrap();
    let jac = DMatrix::from_fn(6, chain.dof(), |r, c| jac[(r, c)]);
    assert!((jac - j).abs().max() < 1e-9);
}

fn check_finite_differences(chain: &Chain, q: &[f64]) {
    let j = chain.jacobian(q).unwrap();
    let h = 1e-6;
    for i in 0..chain.dof() {
        let mut qp = q.to_vec();
        qp[i] += h;
        let mut qm = q.to_vec();
        qm[i] -= h;
        let (tp, tm) = (chain.forward(&qp).unwrap(), chain.forward(&qm).unwrap());
        let dv = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
        let dw = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
        let col = j.column(i);
        assert!(
            (col.fixed_rows::<3>(0) - dv).norm() < 1e-6,
            "linear column {i}"
        );
        assert!(
            (col.fixed_rows::<3>(3) - dw).norm() < 1e-6,
            "angular column {i}"
        );
    }
}

#[test]
fn fixed_joints_are_folded_and_limits_kept() {
    let chain = panda();
    assert_eq!(chain.dof(), 7);
    assert_eq!(chain.base(), "panda_link0");
    assert_eq!(
        chain.joints()[3].range,
        JointRange::new(-3.0718, -0.0698).unwrap()
    );
    // At zero the Panda's flange hangs 0.107 m past joint 7, which sits 0.088 m forward.
    let pose = chain.forward(&[0.0; 7]).unwrap();
    let p = pose.translation.vector;
    assert!(
        (p - Vector3::new(0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107)).norm() < 1e-9,
        "{p}"
    );
    let m = mixed("tool");
    assert_eq!(
        m.joints().iter().map(|j| j.kind).collect::<Vec<_>>(),
        vec![
            JointKind::Continuous,
            JointKind::Prismatic,
            JointKind::Revolute,
            JointKind::Revolute
        ]
    );
    assert!(!m.joints()[0].range.is_bounded());
    let camera = mixed("camera");
    assert_eq!(camera.dof(), 1);
}

#[test]
fn any_link_has_a_chain_and_bad_queries_are_refused() {
    let model = RobotModel::from_urdf_str(MIXED).unwrap();
    assert_eq!(model.root(), "base");
    assert_eq!(model.leaves(), vec!["tool", "camera"]);
    assert_eq!(model.chain("base").unwrap().dof(), 0);
    let mid = model.chain_between("slider", "tool").unwrap();
    assert_eq!(mid.dof(), 2);
    assert!(matches!(
        model.chain("nope"),
        Err(KinematicsError::UnknownLink { .. })
    ));
    assert!(matches!(
        model.chain_between("tool", "camera"),
        Err(KinematicsError::NotAncestor { .. })
    ));
    let chain = model.chain("tool").unwrap();
    assert_eq!(
        chain.forward(&[0.0; 3]).unwrap_err(),
        KinematicsError::JointCount {
            expected: 4,
            got: 3
        }
    );
    assert!(matches!(
        chain.jacobian(&[0.0, f64::NAN, 0.0, 0.0]),
        Err(KinematicsError::NotFinite { index: 1, .. })
    ));
}

#[test]
fn bad_urdf_is_refused_with_a_reason() {
    let err = |xml: &str| RobotModel::from_urdf_str(xml).unwrap_err().to_string();
    assert!(err("<robot name=\"x\"><link name=\"a\"").starts_with("invalid URDF"));
    assert!(err("not xml at all").starts_with("invalid URDF"));
    let two_roots = r#"<robot name="r"><link name="a"/><link name="b"/></robot>"#;
    assert!(
        err(two_roots).contains("2 root links"),
        "{}",
        err(two_roots)
    );
    let unknown = r#"<robot name="r"><link name="a"/><joint name="j" type="fixed"><parent link="a"/><child link="zz"/></joint></robot>"#;
    assert!(err(unknown).contains("unknown link `zz`"));
    let floating = r#"<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="floating"><parent link="a"/><child link="b"/></joint></robot>"#;
    let model = RobotModel::from_urdf_str(floating).unwrap();
    assert!(matches!(
        model.chain("b"),
        Err(KinematicsError::UnsupportedJoint { .. })
    ));
    let limits = r#"<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/><limit lower="1" upper="-1" effort="1" velocity="1"/></joint></robot>"#;
    let model = RobotModel::from_urdf_str(limits).unwrap();
    assert!(matches!(
        model.chain("b"),
        Err(KinematicsError::BadLimits { .. })
    ));
}

const ELBOW: &str = include_str!("../../../models/elbow.urdf");

#[test]
fn manipulability_is_zero_with_a_usable_gradient_at_a_singularity() {
    let chain = RobotModel::from_urdf_str(ELBOW)
        .unwrap()
        .chain("tip")
        .unwrap();
    let q = [0.2, -0.3, 0.0];
    let (w, grad) = chain
        .manipulability(&q, ManipulabilityRows::Position)
        .unwrap();
    assert!(w < 1e-12, "{w}");
    assert!(grad.iter().all(|g| g.is_finite()));
    assert!(
        grad.norm() > 1e-3,
        "the gradient points out of the singularity: {grad}"
    );
    let q2: Vec<f64> = q
        .iter()
        .zip(grad.iter())
        .map(|(q, g)| q + 1e-2 * g)
        .collect();
    assert!(
        chain
            .manipulability(&q2, ManipulabilityRows::Position)
            .unwrap()
            .0
            > 1e-6
    );
}

/// A description as robot packages ship them: materials with textures that name no file,
/// `package://` meshes, inertials, transmissions, Gazebo and `ros2_control` tags.
const DECORATED: &str = r#"<?xml version="1.0"?>
<robot name="decorated" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <material name="skin"><color rgba="1 0.8 0.6 1"/><texture/></material>
  <link name="base">
    <inertial><mass value="2"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <visual>
      <geometry><mesh filename="package://decorated_description/meshes/base.dae"/></geometry>
      <material name="skin"/>
    </visual>
    <collision><geometry><mesh filename="package://decorated_description/meshes/base.stl"/></geometry></collision>
  </link>
  <link name="upper"><visual><geometry><cylinder radius="0.05" length="0.3"/></geometry></visual></link>
  <link name="tip"/>
  <joint name="shoulder" type="revolute">
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <parent link="base"/><child link="upper"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="10" velocity="1"/>
    <dynamics damping="0.1"/>
  </joint>
  <joint name="wrist" type="fixed">
    <origin xyz="0 0 0.3"/>
    <parent link="upper"/><child link="tip"/>
  </joint>
  <transmission name="shoulder_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
  </transmission>
  <gazebo reference="upper"><material>Gazebo/Orange</material></gazebo>
  <ros2_control name="arm" type="system"><hardware><plugin>mock_components/GenericSystem</plugin></hardware></ros2_control>
</robot>"#;

#[test]
fn descriptions_from_robot_packages_load_for_their_kinematics() {
    let model = RobotModel::from_urdf_str(DECORATED).expect("the kinematics reads");
    let chain = model.chain("tip").unwrap();
    assert_eq!(chain.dof(), 1);
    let plain = r#"<robot name="plain"><link name="base"/><link name="upper"/><link name="tip"/>
      <joint name="shoulder" type="revolute"><origin xyz="0 0 0.1"/><parent link="base"/>
        <child link="upper"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" effort="10" velocity="1"/></joint>
      <joint name="wrist" type="fixed"><origin xyz="0 0 0.3"/><parent link="upper"/><child link="tip"/></joint>
    </robot>"#;
    let same = RobotModel::from_urdf_str(plain)
        .unwrap()
        .chain("tip")
        .unwrap();
    let mut a = Kinematics::new(chain.dof());
    let mut b = Kinematics::new(same.dof());
    chain.compute(&[0.4], &mut a).unwrap();
    same.compute(&[0.4], &mut b).unwrap();
    assert_eq!(a.position(), b.position(), "bit for bit");
    assert_eq!(a.jacobian(), b.jacobian());
}

#[test]
fn a_joint_that_breaks_kinematics_is_refused_by_name() {
    let err = |joint: &str| {
        let xml =
            format!(r#"<robot name="r"><link name="a"/><link name="b"/>{joint}<gazebo/></robot>"#);
        RobotModel::from_urdf_str(&xml).unwrap_err().to_string()
    };
    let cases = [
        (
            r#"<joint name="elbow" type="revolute"><origin xyz="1 2"/><parent link="a"/><child link="b"/></joint>"#,
            r#"joint `elbow`: <origin xyz="1 2"> is not 3 finite numbers"#,
        ),
        (
            r#"<joint name="elbow" type="revolute"><axis xyz="0 nan 1"/><parent link="a"/><child link="b"/></joint>"#,
            r#"joint `elbow`: <axis xyz="0 nan 1">"#,
        ),
        (
            r#"<joint name="elbow" type="revolute"><parent link="a"/><child link="b"/><limit lower="low" upper="1"/></joint>"#,
            r#"joint `elbow`: <limit lower="low"> is not 1 finite number"#,
        ),
        (
            r#"<joint name="elbow" type="hinge"><parent link="a"/><child link="b"/></joint>"#,
            "joint `elbow`: type `hinge` is not one of revolute",
        ),
        (
            r#"<joint name="elbow" type="fixed"><child link="b"/></joint>"#,
            r#"joint `elbow`: no <parent link="...">"#,
        ),
        (
            r#"<joint type="fixed"><parent link="a"/><child link="b"/></joint>"#,
            "a <joint> has no name",
        ),
    ];
    for (joint, expected) in cases {
        let error = err(joint);
        assert!(error.contains(expected), "{joint}: {error}");
    }
    let other = RobotModel::from_urdf_str("<sdf version=\"1.6\"/>").unwrap_err();
    assert!(
        other.to_string().contains("root element is <sdf>"),
        "{other}"
    );
}

/// A two-finger gripper on a one-joint arm: the right finger mimics the left one (`<mimic>`,
/// multiplier -1), and a wrist joint mimics the shoulder with a multiplier and an offset.
const GRIPPER: &str = r#"<robot name="gripper">
  <link name="base"/><link name="upper"/><link name="hand"/><link name="left"/><link name="right"/>
  <link name="left_tip"/><link name="right_tip"/>
  <joint name="shoulder" type="revolute"><origin xyz="0 0 0.1"/><parent link="base"/>
    <child link="upper"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5"/></joint>
  <joint name="wrist" type="revolute"><origin xyz="0.3 0 0" rpy="0.2 0 0"/><parent link="upper"/>
    <child link="hand"/><axis xyz="0 0 1"/><limit lower="-3" upper="3"/>
    <mimic joint="shoulder" multiplier="2" offset="0.1"/></joint>
  <joint name="left_finger" type="prismatic"><origin xyz="0.1 0.02 0"/><parent link="hand"/>
    <child link="left"/><axis xyz="0 1 0"/><limit lower="0" upper="0.04"/></joint>
  <joint name="right_finger" type="prismatic"><origin xyz="0.1 -0.02 0"/><parent link="hand"/>
    <child link="right"/><axis xyz="0 1 0"/><limit lower="-0.04" upper="0"/>
    <mimic joint="left_finger" multiplier="-1"/></joint>
  <joint name="left_pad" type="fixed"><origin xyz="0.05 0 0"/><parent link="left"/><child link="left_tip"/></joint>
  <joint name="right_pad" type="fixed"><origin xyz="0.05 0 0"/><parent link="right"/><child link="right_tip"/></joint>
</robot>"#;

/// The same robot with every mimic joint free.
fn unmimicked() -> RobotModel {
    let free = GRIPPER
        .replace(
            r#"<mimic joint="shoulder" multiplier="2" offset="0.1"/>"#,
            "",
        )
        .replace(r#"<mimic joint="left_finger" multiplier="-1"/>"#, "");
    RobotModel::from_urdf_str(&free).unwrap()
}

#[test]
fn mimic_joints_are_driven_by_their_masters() {
    let model = RobotModel::from_urdf_str(GRIPPER).unwrap();
    let free = unmimicked();
    // The right fingertip: the shoulder drives the wrist; the left finger, off the path, drives
    // the right one.
    let right = model.chain("right_tip").unwrap();
    let names: Vec<&str> = right.joints().iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, ["shoulder", "left_finger"]);
    assert_eq!(right.joints()[1].kind, JointKind::Prismatic);
    assert_eq!(right.ranges()[1], JointRange::new(0.0, 0.04).unwrap());
    let full = free.chain("right_tip").unwrap();
    assert_eq!(full.dof(), 3);
    for q in [[0.0, 0.0], [0.4, 0.01], [-1.2, 0.035]] {
        let expanded = [q[0], 2.0 * q[0] + 0.1, -q[1]];
        let (a, b) = (right.forward(&q).unwrap(), full.forward(&expanded).unwrap());
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-12);
        assert!(a.rotation.angle_to(&b.rotation) < 1e-12);
        let (j, jf) = (
            right.jacobian(&q).unwrap(),
            full.jacobian(&expanded).unwrap(),
        );
        let shoulder = jf.column(0) + jf.column(1) * 2.0;
        assert!((j.column(0) - shoulder).norm() < 1e-12, "{j} vs {jf}");
        assert!((j.column(1) + jf.column(2)).norm() < 1e-12, "{j} vs {jf}");
        check_finite_differences(&right, &q);
        // dJ/dq against finite differences of the Jacobian.
        let mut k = right.workspace();
        right.compute(&q, &mut k).unwrap();
        for (i, d) in right.jacobian_derivatives(&k).iter().enumerate() {
            let h = 1e-6;
            let (mut qp, mut qm) = (q.to_vec(), q.to_vec());
            qp[i] += h;
            qm[i] -= h;
            let fd = (right.jacobian(&qp).unwrap() - right.jacobian(&qm).unwrap()) / (2.0 * h);
            assert!((d - &fd).abs().max() < 1e-6, "joint {i}: {d} vs {fd}");
        }
        let (_, grad) = right
            .manipulability(&q, ManipulabilityRows::Position)
            .unwrap();
        assert!(grad.iter().all(|g| g.is_finite()));
    }
    // A workspace made for the dof alone is resized, once, by the first compute.
    let mut k = Kinematics::new(right.dof());
    right.compute(&[0.4, 0.01], &mut k).unwrap();
    assert_eq!(k.jacobian(), &right.jacobian(&[0.4, 0.01]).unwrap());
    // A chain without mimic joints is unchanged by the others' mimics.
    let left = model.chain_between("hand", "left_tip").unwrap();
    assert_eq!(left.dof(), 1);
    assert_eq!(left.joints()[0].name, "left_finger");
}

#[test]
fn a_mimic_that_breaks_kinematics_is_refused_by_name() {
    let with =
        |mimic: &str| GRIPPER.replace(r#"<mimic joint="left_finger" multiplier="-1"/>"#, mimic);
    let cases = [
        (
            r#"<mimic joint="thumb"/>"#,
            "joint `right_finger` mimics unknown joint `thumb`",
        ),
        (
            r#"<mimic joint="left_pad"/>"#,
            "joint `right_finger` mimics `left_pad`, a fixed joint",
        ),
        (
            r#"<mimic/>"#,
            "joint `right_finger`: <mimic> names no joint",
        ),
        (
            r#"<mimic joint="left_finger" multiplier="two"/>"#,
            r#"joint `right_finger`: <mimic multiplier="two"> is not 1 finite number"#,
        ),
        (
            r#"<mimic joint="left_finger" offset="inf"/>"#,
            r#"joint `right_finger`: <mimic offset="inf"> is not 1 finite number"#,
        ),
    ];
    for (mimic, expected) in cases {
        let error = RobotModel::from_urdf_str(&with(mimic))
            .unwrap_err()
            .to_string();
        assert!(error.contains(expected), "{mimic}: {error}");
    }
    let cycle = with(r#"<mimic joint="left_finger"/>"#).replace(
        r#"<limit lower="0" upper="0.04"/></joint>"#,
        r#"<limit lower="0" upper="0.04"/><mimic joint="right_finger"/></joint>"#,
    );
    let error = RobotModel::from_urdf_str(&cycle).unwrap_err().to_string();
    assert!(
        error.contains("in a cycle of mimics: left_finger -> right_finger -> left_finger"),
        "{error}"
    );
    let twice = GRIPPER.replace(r#"name="right_pad""#, r#"name="left_pad""#);
    let error = RobotModel::from_urdf_str(&twice).unwrap_err().to_string();
    assert!(
        error.contains("joint `left_pad` is defined twice"),
        "{error}"
    );
}

/// Mimics of mimics compose: `q3 = 3 q2 + 1`, `q2 = 2 q1 + 0.5`, so `q3 = 6 q1 + 2.5`.
#[test]
fn mimics_of_mimics_compose() {
    let joint = |name: &str, parent: &str, child: &str, mimic: &str| {
        format!(
            r#"<joint name="{name}" type="revolute"><origin xyz="0.2 0 0"/><parent link="{parent}"/>
            <child link="{child}"/><axis xyz="0 0 1"/><limit lower="-9" upper="9"/>{mimic}</joint>"#
        )
    };
    let xml = format!(
        r#"<robot name="r"><link name="a"/><link name="b"/><link name="c"/><link name="d"/>{}{}{}</robot>"#,
        joint("j1", "a", "b", ""),
        joint(
            "j2",
            "b",
            "c",
            r#"<mimic joint="j1" multiplier="2" offset="0.5"/>"#
        ),
        joint(
            "j3",
            "c",
            "d",
            r#"<mimic joint="j2" multiplier="3" offset="1"/>"#
        ),
    );
    let chain = RobotModel::from_urdf_str(&xml).unwrap().chain("d").unwrap();
    assert_eq!(chain.dof(), 1);
    let free = xml
        .replace(r#"<mimic joint="j1" multiplier="2" offset="0.5"/>"#, "")
        .replace(r#"<mimic joint="j2" multiplier="3" offset="1"/>"#, "");
    let full = RobotModel::from_urdf_str(&free)
        .unwrap()
        .chain("d")
        .unwrap();
    let q = 0.3;
    let (a, b) = (
        chain.forward(&[q]).unwrap(),
        full.forward(&[q, 2.0 * q + 0.5, 6.0 * q + 2.5]).unwrap(),
    );
    assert!((a.translation.vector - b.translation.vector).norm() < 1e-12);
    check_finite_differences(&chain, &[q]);
}

/// A chain continued from another that shares its first joints (a fingertip from its hand)
/// is the same, bit for bit, as computed from its base; a parent that kept no partial
/// transforms, or a prefix longer than either chain has, falls back to the whole computation.
#[test]
fn a_chain_continued_from_a_shared_prefix_is_the_same_bit_for_bit() {
    let dexter = RobotModel::from_urdf_str(include_str!("../../../models/dexter.urdf")).unwrap();
    let mixed = RobotModel::from_urdf_str(MIXED).unwrap();
    let pairs = [
        (
            dexter.chain("right_grasp").unwrap(),
            dexter.chain("right_f1_tip").unwrap(),
        ),
        (
            dexter.chain("right_f1_tip").unwrap(),
            dexter.chain("right_f2_tip").unwrap(),
        ),
        (mixed.chain("camera").unwrap(), mixed.chain("tool").unwrap()),
        (mixed.chain("slider").unwrap(), mixed.chain("tool").unwrap()),
    ];
    let bits = |k: &Kinematics| -> Vec<u64> {
        let mut v: Vec<f64> = k.rotation().iter().copied().collect();
        v.extend(k.position().iter());
        v.extend(k.jacobian().iter());
        v.extend(k.axes.iter().flat_map(|a| a.iter().copied()));
        v.extend(k.joint_origins().iter().flat_map(|o| o.iter().copied()));
        v.into_iter().map(f64::to_bits).collect()
    };
    for (parent, child) in pairs {
        let shared = child.shared_prefix(&parent);
        assert!(
            shared > 0,
            "{} and {} share joints",
            parent.tip(),
            child.tip()
        );
        assert_eq!(shared, parent.shared_prefix(&child));
        for k in 0..20 {
            let qp: Vec<f64> = (0..parent.dof())
                .map(|i| (0.37 * (k * 7 + i) as f64).sin())
                .collect();
            let mut qc: Vec<f64> = (0..child.dof())
                .map(|i| (0.53 * (k * 5 + i) as f64).cos())
                .collect();
            qc[..shared].copy_from_slice(&qp[..shared]);
            let mut pk = parent.workspace().keeping_partials();
            parent.compute(&qp, &mut pk).unwrap();
            let mut whole = child.workspace();
            child.compute(&qc, &mut whole).unwrap();
            let mut continued = child.workspace();
            child
                .compute_from(&qc, &mut continued, &pk, shared)
                .unwrap();
            assert_eq!(
                bits(&continued),
                bits(&whole),
                "{} from {}",
                child.tip(),
                parent.tip()
            );
            // Without partials, or asked for more than the parent has: the whole pass.
            let mut plain = parent.workspace();
            parent.compute(&qp, &mut plain).unwrap();
            let mut fallback = child.workspace();
            child
                .compute_from(&qc, &mut fallback, &plain, shared)
                .unwrap();
            assert_eq!(bits(&fallback), bits(&whole));
            for beyond in [parent.dof() + 1, child.dof() + 1] {
                child.compute_from(&qc, &mut fallback, &pk, beyond).unwrap();
                assert_eq!(bits(&fallback), bits(&whole), "{beyond}");
            }
        }
    }
    // Chains from different bases share nothing.
    let head = dexter.chain_between("right_palm", "right_f1_tip").unwrap();
    assert_eq!(
        head.shared_prefix(&dexter.chain("right_f1_tip").unwrap()),
        0
    );
}
