//! The damped least-squares rule: its settings, checked, and the damped solve.

use serde::{Deserialize, Serialize};

use crate::math::{DMatrix, DVector};

/// Why settings were refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SettingsError {
    #[error("{name} must be a finite number above zero, got {value}")]
    NotPositive { name: &'static str, value: f64 },
    #[error("the damping maximum ({max}) must be at least the damping threshold ({threshold})")]
    DampingBelowThreshold { threshold: f64, max: f64 },
}

pub(super) fn positive(name: &'static str, value: f64) -> Result<f64, SettingsError> {
    if value > 0.0 && value.is_finite() {
        Ok(value)
    } else {
        Err(SettingsError::NotPositive { name, value })
    }
}

/// The damping rule of the least-squares pseudoinverse.
///
/// With `s` the smallest singular value of `J` (the square root of the smallest eigenvalue of
/// `J J^T`, or of `J^T J` when `J` has more rows than columns):
///
/// `lambda^2 = 0` when `s >= threshold`, else `lambda^2 = (1 - (s / threshold)^2) * max^2`
///
/// (Nakamura & Hanafusa's rule, on the singular value as Maciejewski & Klein do), and
/// `J# = J^T (J J^T + lambda^2 I)^-1`. Far from singularities this is the exact pseudoinverse; at
/// them the damping reaches `max`.
///
/// **Invariant**: `0 < threshold <= max`, both finite. With it, every singular value's gain
/// `s / (s^2 + lambda^2)` is at most `1 / threshold`, so `|J# g| <= |g| / threshold` everywhere,
/// singular or not.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "DampingFields")]
pub struct Damping {
    threshold: f64,
    max: f64,
}

#[derive(Deserialize)]
struct DampingFields {
    threshold: f64,
    max: f64,
}

impl TryFrom<DampingFields> for Damping {
    type Error = SettingsError;
    fn try_from(f: DampingFields) -> Result<Self, SettingsError> {
        Damping::new(f.threshold, f.max)
    }
}

impl Damping {
    pub fn new(threshold: f64, max: f64) -> Result<Self, SettingsError> {
        let threshold = positive("the damping threshold", threshold)?;
        let max = positive("the damping maximum", max)?;
        if max < threshold {
            return Err(SettingsError::DampingBelowThreshold { threshold, max });
        }
        Ok(Self { threshold, max })
    }

    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    pub fn max(&self) -> f64 {
        self.max
    }

    /// `lambda^2` for smallest singular value `s`.
    pub fn lambda_squared(&self, s: f64) -> f64 {
        if s >= self.threshold {
            0.0
        } else {
            let r = s / self.threshold;
            (1.0 - r * r) * self.max * self.max
        }
    }
}

impl Default for Damping {
    /// 0.05 and 0.1: a 7-DOF arm's translational Jacobian has singular values of order 0.1–1 m/rad
    /// in its workspace, so damping starts only close to a singularity.
    fn default() -> Self {
        Self {
            threshold: 0.05,
            max: 0.1,
        }
    }
}

/// `J# g` by damped least squares (see [`Damping`]). Never NaN for finite input.
pub fn damped_solve(j: &DMatrix<f64>, g: &DVector<f64>, damping: &Damping) -> DVector<f64> {
    let (m, n) = j.shape();
    if m == 0 || n == 0 {
        return DVector::zeros(n);
    }
    let wide = m <= n;
    let gram = if wide {
        j * j.transpose()
    } else {
        j.transpose() * j
    };
    let eig = gram.symmetric_eigen();
    let smallest = eig
        .eigenvalues
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .max(0.0);
    let l2 = damping.lambda_squared(smallest.sqrt());
    let rhs = if wide { g.clone() } else { j.transpose() * g };
    let mut y = eig.eigenvectors.transpose() * rhs;
    for (yi, &ev) in y.iter_mut().zip(eig.eigenvalues.iter()) {
        // ev.max(0) + l2 > 0: l2 is zero only when every eigenvalue is at least threshold^2.
        *yi /= ev.max(0.0) + l2;
    }
    let x = eig.eigenvectors * y;
    if wide { j.transpose() * x } else { x }
}
