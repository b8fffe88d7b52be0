//! The nalgebra aliases the control basis computes with (all `f64`).

pub use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion,
    Vector3,
};

/// A unit vector in R^3 (joint axes, camera rays).
pub type UnitVector3 = Unit<Vector3<f64>>;

/// A geometric Jacobian: 6 rows (linear velocity first, then angular), one column per joint.
pub type Jacobian = nalgebra::Matrix6xX<f64>;

/// Gives `v` length `n`, allocating only when its length differs (it is then zeros; otherwise
/// its values stay, for the caller to overwrite): the control step's per-cycle buffers are sized
/// once and then reused.
pub(crate) fn fit(v: &mut DVector<f64>, n: usize) {
    if v.len() != n {
        *v = DVector::zeros(n);
    }
}
