//! Signal spaces and the typed values that live in them.
//!
//! A [`SignalType`] names a space (configuration of a chain, Cartesian position, …) and fixes its
//! dimension; a [`Signal`] is a value of one type whose dimension and finiteness were checked when
//! it was made. Each type also has an *error space* — where the difference of two signals and a
//! potential's gradient live — which is the same as the value space except for orientation (a unit
//! quaternion, whose errors are rotation vectors in R^3).

use std::f64::consts::PI;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::math::{DVector, UnitQuaternion, Vector3, fit};

/// How a heading is measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadingFrame {
    /// Pan and tilt angles in radians; errors wrap to (-pi, pi].
    PanTilt,
    /// Normalized image-plane coordinates (u, v) of a camera; no wrapping.
    ImagePlane,
}

/// A signal space of the control basis.
///
/// Two signals may be compared (feedback against reference) only when their types are equal,
/// which for configurations means the same chain and the same number of joints.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[non_exhaustive]
pub enum SignalType {
    /// Joint values of a named kinematic chain, R^dof.
    Configuration { chain: String, dof: usize },
    /// A Cartesian position in the world frame, R^3 (metres).
    Position,
    /// A Cartesian orientation, a unit quaternion stored as `[w, x, y, z]`.
    Orientation,
    /// A force, R^3 (newtons).
    Force,
    /// A heading toward a stimulus, R^2.
    Heading { frame: HeadingFrame },
    /// A contact set: one contact magnitude per contact point, R^points.
    Contact { points: usize },
}

impl SignalType {
    /// Shorthand for a configuration type.
    pub fn configuration(chain: impl Into<String>, dof: usize) -> Self {
        Self::Configuration {
            chain: chain.into(),
            dof,
        }
    }

    /// The number of values a signal of this type carries.
    pub fn dim(&self) -> usize {
        match self {
            Self::Configuration { dof, .. } => *dof,
            Self::Position | Self::Force => 3,
            Self::Orientation => 4,
            Self::Heading { .. } => 2,
            Self::Contact { points } => *points,
        }
    }

    /// The dimension of the error (tangent) space: differences and gradients.
    pub fn error_dim(&self) -> usize {
        match self {
            Self::Orientation => 3,
            other => other.dim(),
        }
    }

    /// `feedback - reference` in the error space of this type.
    ///
    /// Pan/tilt headings wrap each angle to (-pi, pi]; orientations give the rotation vector of
    /// `feedback * reference^-1` (world frame), whose rate is the angular velocity to first order.
    /// Both signals must be of this type, or the error says which is not.
    pub fn error(
        &self,
        feedback: &Signal,
        reference: &Signal,
    ) -> Result<DVector<f64>, SignalError> {
        let mut out = DVector::zeros(self.error_dim());
        self.error_into(feedback, reference, &mut out)?;
        Ok(out)
    }

    /// [`error`](Self::error) into `out`, which is resized only when its length is not the
    /// error dimension (so a buffer reused every cycle allocates once).
    pub fn error_into(
        &self,
        feedback: &Signal,
        reference: &Signal,
        out: &mut DVector<f64>,
    ) -> Result<(), SignalError> {
        if let Some(other) = [feedback.ty(), reference.ty()]
            .into_iter()
            .find(|t| *t != self)
        {
            return Err(SignalError::Mismatch {
                expected: self.clone(),
                got: other.clone(),
            });
        }
        let (f, r) = (feedback.values(), reference.values());
        fit(out, self.error_dim());
        match self {
            Self::Orientation => {
                let qf = quaternion(f);
                let qr = quaternion(r);
                out.copy_from(&(qf * qr.inverse()).scaled_axis());
            }
            Self::Heading {
                frame: HeadingFrame::PanTilt,
            } => {
                for ((e, a), b) in out.iter_mut().zip(f).zip(r) {
                    *e = wrap_angle(a - b);
                }
            }
            _ => {
                for ((e, a), b) in out.iter_mut().zip(f).zip(r) {
                    *e = a - b;
                }
            }
        }
        Ok(())
    }
}

impl fmt::Display for SignalType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Configuration { chain, dof } => write!(f, "configuration({chain}, {dof})"),
            Self::Position => f.write_str("position"),
            Self::Orientation => f.write_str("orientation"),
            Self::Force => f.write_str("force"),
            Self::Heading {
                frame: HeadingFrame::PanTilt,
            } => f.write_str("heading(pan_tilt)"),
            Self::Heading {
                frame: HeadingFrame::ImagePlane,
            } => f.write_str("heading(image_plane)"),
            Self::Contact { points } => write!(f, "contact({points})"),
        }
    }
}

/// Why a signal value was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SignalError {
    #[error("a {ty} signal has {expected} values, got {got}")]
    Dimension {
        ty: SignalType,
        expected: usize,
        got: usize,
    },
    #[error("value {index} of a {ty} signal is not finite ({value})")]
    NotFinite {
        ty: SignalType,
        index: usize,
        value: f64,
    },
    #[error("an orientation must be a unit quaternion [w, x, y, z], got norm {norm}")]
    NotUnit { norm: f64 },
    #[error("a {expected} error needs two {expected} signals, got a {got} one")]
    Mismatch {
        expected: SignalType,
        got: SignalType,
    },
}

/// A value of a signal space.
///
/// **Invariant**: `values.len() == ty.dim()`, every value is finite, and an orientation is a unit
/// quaternion (normalized on construction when within 1e-3 of unit norm).
#[derive(Debug, PartialEq, Serialize)]
pub struct Signal {
    ty: SignalType,
    values: Vec<f64>,
}

impl Clone for Signal {
    fn clone(&self) -> Self {
        Self {
            ty: self.ty.clone(),
            values: self.values.clone(),
        }
    }

    /// Copies `source` into this signal's own storage: nothing allocated when the two have the
    /// same type (a sensor's reading of the step before).
    fn clone_from(&mut self, source: &Self) {
        if self.ty != source.ty {
            self.ty.clone_from(&source.ty);
        }
        self.values.clone_from(&source.values);
    }
}

impl Signal {
    /// Checks `values` against `ty`.
    pub fn new(ty: SignalType, values: impl Into<Vec<f64>>) -> Result<Self, SignalError> {
        let mut values = values.into();
        let norm = check(&ty, &values)?;
        values.iter_mut().for_each(|v| *v /= norm);
        Ok(Self { ty, values })
    }

    /// Replaces the values in place (the type stays), checked as [`Signal::new`] checks them;
    /// on error the signal is unchanged. Allocates nothing: for sensors updated every cycle.
    pub fn set(&mut self, values: &[f64]) -> Result<(), SignalError> {
        let norm = check(&self.ty, values)?;
        for (v, x) in self.values.iter_mut().zip(values) {
            *v = x / norm;
        }
        Ok(())
    }

    /// An orientation signal from a rotation.
    pub fn orientation(q: &UnitQuaternion<f64>) -> Result<Self, SignalError> {
        Self::new(SignalType::Orientation, vec![q.w, q.i, q.j, q.k])
    }

    /// A position signal from a vector (callers guarantee finiteness, e.g. forward kinematics of
    /// finite joint values).
    pub fn position(p: &Vector3<f64>) -> Result<Self, SignalError> {
        Self::new(SignalType::Position, p.as_slice())
    }

    pub fn ty(&self) -> &SignalType {
        &self.ty
    }

    pub fn values(&self) -> &[f64] {
        &self.values
    }
}

/// Checks `values` against `ty`; the norm to divide them by (that of an orientation's
/// quaternion, 1 for other types).
fn check(ty: &SignalType, values: &[f64]) -> Result<f64, SignalError> {
    if values.len() != ty.dim() {
        return Err(SignalError::Dimension {
            expected: ty.dim(),
            got: values.len(),
            ty: ty.clone(),
        });
    }
    if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(SignalError::NotFinite {
            ty: ty.clone(),
            index,
            value,
        });
    }
    if *ty != SignalType::Orientation {
        return Ok(1.0);
    }
    let norm = values.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > 1e-3 {
        return Err(SignalError::NotUnit { norm });
    }
    Ok(norm)
}

impl<'de> Deserialize<'de> for Signal {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        struct Raw {
            ty: SignalType,
            values: Vec<f64>,
        }
        let raw = Raw::deserialize(d)?;
        Signal::new(raw.ty, raw.values).map_err(serde::de::Error::custom)
    }
}

/// An orientation signal's values as a rotation (unit by the signal's invariant).
fn quaternion(v: &[f64]) -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(v[0], v[1], v[2], v[3]))
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI { w + 2.0 * PI } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dimension_and_finiteness_are_checked() {
        assert!(matches!(
            Signal::new(SignalType::Position, vec![1.0, 2.0]),
            Err(SignalError::Dimension {
                expected: 3,
                got: 2,
                ..
            })
        ));
        assert!(matches!(
            Signal::new(SignalType::Force, vec![1.0, f64::NAN, 0.0]),
            Err(SignalError::NotFinite { index: 1, .. })
        ));
        assert!(matches!(
            Signal::new(SignalType::Orientation, vec![2.0, 0.0, 0.0, 0.0]),
            Err(SignalError::NotUnit { .. })
        ));
        let s = Signal::new(SignalType::configuration("arm", 2), vec![0.1, 0.2]).unwrap();
        assert_eq!(s.values(), &[0.1, 0.2]);
    }

    #[test]
    fn deserializing_rechecks_the_invariant() {
        let bad = r#"{"ty":{"kind":"position"},"values":[1.0]}"#;
        let err = serde_json::from_str::<Signal>(bad).unwrap_err().to_string();
        assert!(err.contains("3 values, got 1"), "{err}");
        let good = Signal::new(SignalType::Force, vec![0.0, 1.0, 2.0]).unwrap();
        let json = serde_json::to_string(&good).unwrap();
        assert_eq!(serde_json::from_str::<Signal>(&json).unwrap(), good);
    }

    #[test]
    fn pan_tilt_errors_wrap() {
        let ty = SignalType::Heading {
            frame: HeadingFrame::PanTilt,
        };
        let a = Signal::new(ty.clone(), vec![3.0, 0.0]).unwrap();
        let b = Signal::new(ty.clone(), vec![-3.0, 0.0]).unwrap();
        let e = ty.error(&a, &b).unwrap();
        assert!((e[0] - (6.0 - 2.0 * PI)).abs() < 1e-12);
        // Issue 11: signals of another type are refused, not a panic.
        let short = Signal::new(SignalType::Force, vec![0.0; 3]).unwrap();
        assert!(matches!(
            ty.error(&a, &short),
            Err(SignalError::Mismatch { .. })
        ));
        assert!(SignalType::Orientation.error(&a, &b).is_err());
    }

    #[test]
    fn orientation_error_is_the_rotation_vector() {
        let qr = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let delta = Vector3::new(0.01, -0.02, 0.03);
        let qf = UnitQuaternion::from_scaled_axis(delta) * qr;
        let e = SignalType::Orientation
            .error(
                &Signal::orientation(&qf).unwrap(),
                &Signal::orientation(&qr).unwrap(),
            )
            .unwrap();
        assert!((Vector3::new(e[0], e[1], e[2]) - delta).norm() < 1e-12);
    }

    #[test]
    fn wrap_angle_range() {
        for a in [-10.0, -PI, -1.0, 0.0, 1.0, PI, 7.0] {
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            assert!(
                ((a - w) / (2.0 * PI)).fract().abs() < 1e-9
                    || ((a - w) / (2.0 * PI)).fract().abs() > 1.0 - 1e-9
            );
        }
    }
}
