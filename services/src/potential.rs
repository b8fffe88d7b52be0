//! Potential functions `phi(sigma)` and their gradients.
//!
//! Every potential is evaluated in the *error space* of its input signal: it returns `phi` and
//! `grad = d(phi)/d(sigma)`, which a controller maps to motor variables through the task Jacobian.
//! Potentials are minimized; conditioning objectives that are maximized (manipulability) are
//! negated so that every controller descends.
//!
//! The harmonic potential is not a formula of its input: its field is planned around the world's
//! obstacles ([`crate::world`], [`crate::harmonic`]) and supplied by the plant with
//! [`crate::Plant::field`]; [`harmonic`] evaluates it.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::harmonic::{HarmonicError, HarmonicField};
use crate::kinematics::{Chain, JointRange, KinematicsError, ManipulabilityRows};
use crate::math::{DVector, Point3, fit};
use crate::signal::{Signal, SignalError, SignalType};

/// The potential functions of the control basis (the set Omega_phi).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum PotentialKind {
    /// Hooke's law, `phi = 1/2 e^T e` with `e = sigma - sigma_ref`, on any signal type.
    Hooke,
    /// Kinematic conditioning: `phi = -sqrt(det(J J^T))` of a chain's translational Jacobian.
    Manipulability,
    /// Joint-range centring: `phi = 1/2 sum(((q_i - c_i) / h_i)^2)` with `c_i` the middle and `h_i`
    /// the half-width of joint `i`'s range; unbounded joints do not count.
    JointCentring,
    /// The collision-free harmonic potential (log form, `phi = -ln(1 - u)`) of a planned field
    /// over Cartesian positions: a hand through its arm's Jacobian, or a base's position. With a
    /// reference (a position: a triangulated ball) the goal is that position, and the controller
    /// plans its field toward it over the occupancy of the robot's world the plant supplies
    /// ([`crate::Plant::occupancy`], [`crate::world::FieldPlanner`]); without one the goal is in
    /// a field the plant supplies ([`crate::Plant::field`]). Without either the controller reads
    /// absent. It descends the field's direction with a bounded step
    /// ([`HarmonicField::descent`]), and converges only in the goal cell (a navigation
    /// function's one rest; see [`crate::control::Contribution::away`]).
    Harmonic,
}

impl PotentialKind {
    pub const ALL: [PotentialKind; 4] = [
        Self::Hooke,
        Self::Manipulability,
        Self::JointCentring,
        Self::Harmonic,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Hooke => "hooke",
            Self::Manipulability => "manipulability",
            Self::JointCentring => "joint_centring",
            Self::Harmonic => "harmonic",
        }
    }

    /// Whether the potential takes feedback of this type.
    pub fn accepts(self, ty: &SignalType) -> bool {
        match self {
            Self::Hooke => true,
            Self::Manipulability | Self::JointCentring => {
                matches!(ty, SignalType::Configuration { .. })
            }
            Self::Harmonic => matches!(ty, SignalType::Position),
        }
    }

    /// What [`accepts`](Self::accepts) takes, for error messages.
    pub fn input_description(self) -> &'static str {
        match self {
            Self::Hooke => "any signal",
            Self::Manipulability | Self::JointCentring => "a configuration",
            Self::Harmonic => "a position",
        }
    }

    /// Whether the potential compares its feedback against a reference signal.
    pub fn needs_reference(self) -> bool {
        self == Self::Hooke
    }

    /// Whether the potential may take a reference: Hooke's law must, the harmonic potential may
    /// (its goal).
    pub fn takes_reference(self) -> bool {
        matches!(self, Self::Hooke | Self::Harmonic)
    }

    /// Whether the effector must be the very configuration the potential is defined on (no
    /// Jacobian mapping): conditioning and centring are properties of the effector's own joints.
    pub fn needs_direct_effector(self) -> bool {
        !matches!(self, Self::Hooke | Self::Harmonic)
    }
}

impl fmt::Display for PotentialKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A potential's value and gradient (in the error space of its input).
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    pub phi: f64,
    pub gradient: DVector<f64>,
}

/// Hooke's law on an error vector: `phi = 1/2 |e|^2`, gradient `e`.
pub fn hooke(error: DVector<f64>) -> Evaluation {
    Evaluation {
        phi: 0.5 * error.norm_squared(),
        gradient: error,
    }
}

impl Evaluation {
    /// An evaluation to fill in (`phi` 0, no gradient; allocates nothing).
    pub fn empty() -> Self {
        Self {
            phi: 0.0,
            gradient: DVector::zeros(0),
        }
    }
}

/// Hooke's law between a feedback and a reference of the same type (refused otherwise).
pub fn hooke_between(feedback: &Signal, reference: &Signal) -> Result<Evaluation, SignalError> {
    let mut out = Evaluation::empty();
    hooke_between_into(feedback, reference, &mut out)?;
    Ok(out)
}

/// [`hooke_between`] into `out`, reusing its gradient's storage.
pub fn hooke_between_into(
    feedback: &Signal,
    reference: &Signal,
    out: &mut Evaluation,
) -> Result<(), SignalError> {
    feedback
        .ty()
        .error_into(feedback, reference, &mut out.gradient)?;
    out.phi = 0.5 * out.gradient.norm_squared();
    Ok(())
}

/// Joint-range centring at `q` for `ranges` (one per joint value, or refused; unbounded joints
/// weigh nothing).
pub fn joint_centring(q: &[f64], ranges: &[JointRange]) -> Result<Evaluation, KinematicsError> {
    let mut out = Evaluation::empty();
    joint_centring_into(q, ranges, &mut out)?;
    Ok(out)
}

/// [`joint_centring`] into `out`, reusing its gradient's storage.
pub fn joint_centring_into(
    q: &[f64],
    ranges: &[JointRange],
    out: &mut Evaluation,
) -> Result<(), KinematicsError> {
    if q.len() != ranges.len() {
        return Err(KinematicsError::JointCount {
            expected: ranges.len(),
            got: q.len(),
        });
    }
    fit(&mut out.gradient, q.len());
    let mut phi = 0.0;
    for ((g, &qi), r) in out.gradient.iter_mut().zip(q).zip(ranges) {
        *g = if !r.is_bounded() || r.upper() <= r.lower() {
            0.0
        } else {
            let half = 0.5 * (r.upper() - r.lower());
            let d = (qi - 0.5 * (r.upper() + r.lower())) / half;
            phi += 0.5 * d * d;
            d / half
        };
    }
    out.phi = phi;
    Ok(())
}

/// The harmonic potential of `field` at a position signal's values `[x, y, z]` (world frame):
/// `phi` and its gradient per metre. Refused outside the field's grid, in an occupied cell or in
/// one cut off from the goal (see [`HarmonicField`]); never NaN.
pub fn harmonic(field: &HarmonicField, position: &[f64]) -> Result<Evaluation, HarmonicError> {
    let &[x, y, z] = position else {
        return Err(HarmonicError::LengthMismatch {
            expected: 3,
            got: position.len(),
        });
    };
    field.evaluate(&Point3::new(x, y, z))
}

/// Kinematic conditioning of `chain` at `q`: `phi = -w`, `w = sqrt(det(J J^T))` over the
/// translational rows.
pub fn manipulability(chain: &Chain, q: &[f64]) -> Result<Evaluation, KinematicsError> {
    let (w, grad) = chain.manipulability(q, ManipulabilityRows::Position)?;
    Ok(Evaluation {
        phi: -w,
        gradient: -grad,
    })
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::signal::HeadingFrame;

    fn fd_check(f: impl Fn(&[f64]) -> Evaluation, x: &[f64]) {
        let g = f(x).gradient;
        let h = 1e-6;
        for i in 0..x.len() {
            let mut xp = x.to_vec();
            xp[i] += h;
            let mut xm = x.to_vec();
            xm[i] -= h;
            let fd = (f(&xp).phi - f(&xm).phi) / (2.0 * h);
            assert!(
                (g[i] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                "component {i}: {} vs {fd}",
                g[i]
            );
        }
    }

    fn types() -> Vec<SignalType> {
        vec![
            SignalType::configuration("arm", 4),
            SignalType::Position,
            SignalType::Force,
            SignalType::Heading {
                frame: HeadingFrame::PanTilt,
            },
            SignalType::Heading {
                frame: HeadingFrame::ImagePlane,
            },
            SignalType::Contact { points: 3 },
        ]
    }

    proptest! {
        #![proptest_config(crate::test_config(256))]

        #[test]
        fn hooke_gradient_matches_finite_differences(
            x in prop::collection::vec(-1.5f64..1.5, 4),
            r in prop::collection::vec(-1.5f64..1.5, 4),
        ) {
            for ty in types() {
                let n = ty.dim();
                let reference = Signal::new(ty.clone(), &r[..n]).unwrap();
                let f = |v: &[f64]| {
                    hooke_between(&Signal::new(ty.clone(), v).unwrap(), &reference).unwrap()
                };
                fd_check(f, &x[..n]);
            }
        }

        #[test]
        fn orientation_hooke_gradient_matches_finite_differences(
            a in prop::array::uniform3(-1.0f64..1.0),
            b in prop::array::uniform3(-1.0f64..1.0),
        ) {
            // Perturb the feedback by a small world-frame rotation vector: the gradient of phi with
            // respect to that vector is the error itself (to first order, for errors below pi).
            use crate::math::{UnitQuaternion, Vector3};
            let qf = UnitQuaternion::from_scaled_axis(Vector3::from(a));
            let qr = UnitQuaternion::from_scaled_axis(Vector3::from(b));
            let reference = Signal::orientation(&qr).unwrap();
            let f = |v: &[f64]| {
                let q = UnitQuaternion::from_scaled_axis(Vector3::new(v[0], v[1], v[2])) * qf;
                hooke_between(&Signal::orientation(&q).unwrap(), &reference).unwrap()
            };
            let e = f(&[0.0; 3]);
            prop_assume!(e.gradient.norm() < 2.5);
            // The exact gradient of 1/2|log(dR R_f R_r^-1)|^2 at dR = I is J_l^-T e with J_l the left
            // Jacobian of SO(3); J_l^T e = e because e is J_l's axis. So the gradient is e.
            fd_check(f, &[0.0; 3]);
        }

        #[test]
        fn centring_gradient_matches_finite_differences(q in prop::collection::vec(-2.0f64..2.0, 4)) {
            let ranges = [
                JointRange::new(-1.0, 2.0).unwrap(),
                JointRange::new(-3.0, -0.5).unwrap(),
                JointRange::UNBOUNDED,
                JointRange::new(0.0, 0.0).unwrap(),
            ];
            fd_check(|v| joint_centring(v, &ranges).unwrap(), &q);
        }
    }

    #[test]
    fn centring_is_zero_in_the_middle() {
        let ranges = [JointRange::new(-1.0, 3.0).unwrap()];
        assert_eq!(joint_centring(&[1.0], &ranges).unwrap().phi, 0.0);
        assert_eq!(joint_centring(&[3.0], &ranges).unwrap().phi, 0.5);
        // Issue 11: mismatched lengths are refused, not a panic.
        assert_eq!(
            joint_centring(&[1.0, 2.0], &ranges),
            Err(KinematicsError::JointCount {
                expected: 1,
                got: 2
            })
        );
    }

    #[test]
    fn manipulability_gradient_matches_finite_differences() {
        let model =
            crate::kinematics::RobotModel::from_urdf_str(include_str!("../../models/panda.urdf"))
                .unwrap();
        let chain = model.chain("panda_hand").unwrap();
        fd_check(
            |q| manipulability(&chain, q).unwrap(),
            &[0.3, -0.4, 0.2, -1.8, 0.1, 1.6, 0.5],
        );
    }
}
