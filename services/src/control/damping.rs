//! The damped least-squares rule: its settings, checked, and the damped solve.

use serde::{Deserialize, Serialize};

use nalgebra::storage::Storage;
use nalgebra::{Dyn, Matrix, SMatrix, SVector};

use crate::math::{DMatrix, DVector};

/// Why settings were refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SettingsError {
    #[error("{name} must be a finite number above zero, got {value}")]
    NotPositive { name: &'static str, value: f64 },
    #[error("the damping maximum ({max}) must be at least the damping threshold ({threshold})")]
    DampingBelowThreshold { threshold: f64, max: f64 },
    #[error("{name} must be a finite number of at least zero, got {value}")]
    Negative { name: &'static str, value: f64 },
}

pub(super) fn non_negative(name: &'static str, value: f64) -> Result<f64, SettingsError> {
    if value >= 0.0 && value.is_finite() {
        Ok(value)
    } else {
        Err(SettingsError::Negative { name, value })
    }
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

/// The solve with a `K x K` Gram matrix on the stack (a macro rather than a function generic
/// over `K`: nalgebra's decompositions need bounds that only concrete sizes meet).
macro_rules! solve_fixed {
    ($k:literal, $j:expr, $g:expr, $damping:expr, $out:expr) => {{
        let (j, g, damping, out) = ($j, $g, $damping, $out);
        let (m, n) = j.shape();
        let wide = m <= n;
        let mut gram = SMatrix::<f64, $k, $k>::zeros();
        let mut rhs = SVector::<f64, $k>::zeros();
        if wide {
            // J J^T as the sum of each column's outer product (columns are contiguous).
            for c in 0..n {
                let col = j.column(c);
                for a in 0..$k {
                    for b in 0..=a {
                        gram[(a, b)] += col[a] * col[b];
                    }
                }
            }
            for a in 0..$k {
                rhs[a] = g[a];
            }
        } else {
            for a in 0..$k {
                let ca = j.column(a);
                for b in 0..=a {
                    gram[(a, b)] = ca.dot(&j.column(b));
                }
                rhs[a] = ca.iter().zip(g).map(|(x, y)| x * y).sum();
            }
        }
        for a in 0..$k {
            for b in 0..a {
                gram[(b, a)] = gram[(a, b)];
            }
        }
        let identity = SMatrix::<f64, $k, $k>::identity();
        let t2 = damping.threshold() * damping.threshold();
        let l2 = if (gram - identity * t2).cholesky().is_some() {
            0.0
        } else {
            let smallest = gram.symmetric_eigenvalues().min().max(0.0);
            damping.lambda_squared(smallest.sqrt())
        };
        let Some(factor) = (gram + identity * l2).cholesky() else {
            // Only when `G` is singular to rounding and `lambda^2` is at rounding level too:
            // the eigenvalue form.
            return solve_dynamic(j, g, damping, out);
        };
        let y = factor.solve(&rhs);
        if wide {
            for (c, o) in out.iter_mut().enumerate() {
                *o = j.column(c).dot(&y);
            }
        } else {
            out.copy_from_slice(y.as_slice());
        }
    }};
}

/// `J# g` by damped least squares (see [`Damping`]). Never NaN for finite input.
pub fn damped_solve(j: &DMatrix<f64>, g: &DVector<f64>, damping: &Damping) -> DVector<f64> {
    let mut out = DVector::zeros(j.ncols());
    damped_solve_into(j, g.as_slice(), damping, out.as_mut_slice());
    out
}

/// [`damped_solve`] into `out` (`J`'s column count long, overwritten). Allocates nothing when
/// `J` has at most six rows or at most six columns (positions, orientations, forces and
/// headings through any effector, any signal into an effector of up to six joints), and is then
/// a Cholesky solve on the stack.
///
/// With `G` the smaller Gram matrix (`J J^T`, or `J^T J` for a tall `J`), its smallest
/// eigenvalue is at least `threshold^2` exactly when `G - threshold^2 I` has a Cholesky
/// factor: then there is no damping and no eigenvalue is computed, which is the case away from
/// singularities. Otherwise the smallest eigenvalue gives `lambda^2` by the rule. The rule is
/// continuous at the threshold (`lambda^2` reaches zero there), so rounding on either side of
/// the test changes the step only at rounding level.
pub fn damped_solve_into<S: Storage<f64, Dyn, Dyn>>(
    j: &Matrix<f64, Dyn, Dyn, S>,
    g: &[f64],
    damping: &Damping,
    out: &mut [f64],
) {
    let (m, n) = j.shape();
    assert_eq!(g.len(), m, "one gradient value per Jacobian row");
    assert_eq!(out.len(), n, "one output value per Jacobian column");
    if m == 0 || n == 0 {
        out.fill(0.0);
        return;
    }
    match m.min(n) {
        1 => solve_fixed!(1, j, g, damping, out),
        2 => solve_fixed!(2, j, g, damping, out),
        3 => solve_fixed!(3, j, g, damping, out),
        4 => solve_fixed!(4, j, g, damping, out),
        5 => solve_fixed!(5, j, g, damping, out),
        6 => solve_fixed!(6, j, g, damping, out),
        _ => solve_dynamic(j, g, damping, out),
    }
}

/// The solve for larger Gram matrices (allocates), by eigendecomposition.
fn solve_dynamic<S: Storage<f64, Dyn, Dyn>>(
    j: &Matrix<f64, Dyn, Dyn, S>,
    g: &[f64],
    damping: &Damping,
    out: &mut [f64],
) {
    let (m, n) = j.shape();
    let wide = m <= n;
    let g = DVector::from_column_slice(g);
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
    let rhs = if wide { g } else { j.transpose() * g };
    let mut y = eig.eigenvectors.transpose() * rhs;
    for (yi, &ev) in y.iter_mut().zip(eig.eigenvalues.iter()) {
        // ev.max(0) + l2 > 0: l2 is zero only when every eigenvalue is at least threshold^2.
        *yi /= ev.max(0.0) + l2;
    }
    let x = eig.eigenvectors * y;
    let x = if wide { j.transpose() * x } else { x };
    out.copy_from_slice(x.as_slice());
}
