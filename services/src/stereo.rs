//! Stereo triangulation: a 3D point from two camera headings and known camera poses.
//!
//! Camera frames follow the body convention: `+x` along the optical axis, `+y` left, `+z` up. A
//! heading `(pan, tilt)` in a camera's frame is the ray `(cos t cos p, cos t sin p, sin t)`: pan
//! turns left, tilt up. The point is the midpoint of the shortest segment between the two rays;
//! that segment's length (`gap`) says how well the two measurements agree.

use crate::math::{Isometry3, Point3, Vector3};

/// Why two rays give no point.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StereoError {
    #[error("a heading or camera pose is not finite")]
    NotFinite,
    #[error("the rays are parallel (angle between them {angle:.2e} rad): the point is at infinity")]
    Parallel { angle: f64 },
    #[error("the rays meet behind camera {camera} (depth {depth:.3} m)")]
    Behind { camera: usize, depth: f64 },
}

/// A triangulated point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triangulation {
    pub point: Point3<f64>,
    /// Length of the shortest segment between the rays, metres.
    pub gap: f64,
    /// Distance along each ray to its closest point.
    pub depths: [f64; 2],
}

/// The unit ray of a heading in a camera's own frame.
pub fn ray(pan: f64, tilt: f64) -> Vector3<f64> {
    let (sp, cp) = pan.sin_cos();
    let (st, ct) = tilt.sin_cos();
    Vector3::new(ct * cp, ct * sp, st)
}

/// The heading `(pan, tilt)` of a point given in a camera's frame.
pub fn heading(p: &Vector3<f64>) -> (f64, f64) {
    (p.y.atan2(p.x), p.z.atan2((p.x * p.x + p.y * p.y).sqrt()))
}

/// Triangulates from headings `(pan, tilt)` seen by two cameras at `poses` (camera to world).
pub fn triangulate(
    poses: [&Isometry3<f64>; 2],
    headings: [(f64, f64); 2],
) -> Result<Triangulation, StereoError> {
    let finite = headings.iter().all(|(p, t)| p.is_finite() && t.is_finite())
        && poses.iter().all(|p| {
            p.translation.vector.iter().all(|v| v.is_finite())
                && p.rotation.coords.iter().all(|v| v.is_finite())
        });
    if !finite {
        return Err(StereoError::NotFinite);
    }
    let o = [poses[0].translation.vector, poses[1].translation.vector];
    let d = [
        poses[0].rotation * ray(headings[0].0, headings[0].1),
        poses[1].rotation * ray(headings[1].0, headings[1].1),
    ];
    // Minimize |o0 + s d0 - (o1 + t d1)|: with unit d, b = d0.d1, w = o0 - o1,
    // s = (b (d1.w) - d0.w) / (1 - b^2), t = ((d1.w) - b (d0.w)) / (1 - b^2).
    let w = o[0] - o[1];
    let b = d[0].dot(&d[1]);
    let denom = 1.0 - b * b;
    let angle = d[0].cross(&d[1]).norm().asin();
    if denom < 1e-12 {
        return Err(StereoError::Parallel { angle });
    }
    let (dw0, dw1) = (d[0].dot(&w), d[1].dot(&w));
    let s = (b * dw1 - dw0) / denom;
    let t = (dw1 - b * dw0) / denom;
    for (camera, depth) in [(0, s), (1, t)] {
        if depth <= 0.0 {
            return Err(StereoError::Behind { camera, depth });
        }
    }
    let p0 = o[0] + d[0] * s;
    let p1 = o[1] + d[1] * t;
    Ok(Triangulation {
        point: Point3::from((p0 + p1) * 0.5),
        gap: (p0 - p1).norm(),
        depths: [s, t],
    })
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::math::{Translation3, UnitQuaternion};

    /// Two cameras 12 cm apart at 1.2 m height, looking along +x turned by `yaw`, tilted down 0.1.
    fn rig(yaw: f64) -> [Isometry3<f64>; 2] {
        let rot = UnitQuaternion::from_euler_angles(0.0, 0.1, yaw);
        [0.06, -0.06].map(|y| {
            let centre = Vector3::new(0.0, 0.0, 1.2) + rot * Vector3::new(0.0, y, 0.0);
            Isometry3::from_parts(Translation3::from(centre), rot)
        })
    }

    fn seen(cam: &Isometry3<f64>, p: &Point3<f64>) -> (f64, f64) {
        heading(&(cam.inverse() * p).coords)
    }

    proptest! {
        #![proptest_config(crate::test_config(256))]

        #[test]
        fn exact_headings_give_the_point(x in 0.4f64..2.0, y in -0.5f64..0.5, z in 0.5f64..1.5, yaw in -0.3f64..0.3) {
            let cams = rig(yaw);
            let p = Point3::new(x, y, z);
            let t = triangulate([&cams[0], &cams[1]], [seen(&cams[0], &p), seen(&cams[1], &p)]).unwrap();
            prop_assert!((t.point - p).norm() < 1e-9);
            prop_assert!(t.gap < 1e-9);
        }

        #[test]
        fn noisy_headings_stay_within_the_predicted_error(
            x in 0.4f64..1.5, y in -0.4f64..0.4, z in 0.8f64..1.4,
            noise in prop::array::uniform4(-1e-3f64..1e-3),
        ) {
            // 1 mrad of heading noise at range r and baseline b moves the point by about r^2/b mrad
            // in depth and r mrad across: bound the error by that, with a factor 3 of slack.
            let cams = rig(0.0);
            let p = Point3::new(x, y, z);
            let (a, b) = (seen(&cams[0], &p), seen(&cams[1], &p));
            let t = triangulate([&cams[0], &cams[1]], [(a.0 + noise[0], a.1 + noise[1]), (b.0 + noise[2], b.1 + noise[3])]).unwrap();
            let range = (p.coords - Vector3::new(0.0, 0.0, 1.2)).norm();
            let bound = 3.0 * 1e-3 * (range * range / 0.12 + range);
            prop_assert!((t.point - p).norm() < bound, "error {} > {bound}", (t.point - p).norm());
        }
    }

    #[test]
    fn degenerate_rays_are_refused() {
        let cams = rig(0.0);
        assert!(matches!(
            triangulate([&cams[0], &cams[1]], [(0.0, 0.0), (0.0, 0.0)]),
            Err(StereoError::Parallel { .. })
        ));
        // Diverging rays meet behind the cameras.
        assert!(matches!(
            triangulate([&cams[0], &cams[1]], [(0.2, 0.0), (-0.2, 0.0)]),
            Err(StereoError::Behind { .. })
        ));
        assert_eq!(
            triangulate([&cams[0], &cams[1]], [(f64::NAN, 0.0), (0.0, 0.0)]),
            Err(StereoError::NotFinite)
        );
    }
}
