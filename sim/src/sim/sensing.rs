//! Reading the simulated sensors each step: encoders, link positions with their Jacobians,
//! fingertip contacts, cameras (what each sees of a hue, with the image Jacobian), stereo
//! triangulation and depth, each with its seeded noise.

use cb_actors::Sensed;
use cb_services::kinematics::Kinematics;
use cb_services::math::{DMatrix, Point3, Vector3};
use cb_services::{Signal, stereo};
use rand::Rng;

use super::{
    CONTACT_RANGE, CONTACT_STIFFNESS, FINGER_LENGTH, HALF_FOV_TAN, SATURATED, Sim, Source, hue_name,
};

impl Sim {
    fn gauss(&mut self, sd: f64) -> f64 {
        if sd == 0.0 {
            return 0.0;
        }
        // Box-Muller on the seeded stream.
        let u1: f64 = 1.0 - self.rng.r#gen::<f64>();
        let u2: f64 = self.rng.r#gen::<f64>();
        sd * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    pub(super) fn read(&mut self, i: usize) -> Sensed {
        match self.sensors[i].source {
            Source::Joints(e) => {
                let noise = self.config.encoder_noise;
                let mut q = Vec::with_capacity(self.effectors[e].joints.len());
                for k in 0..self.effectors[e].joints.len() {
                    let j = self.effectors[e].joints[k];
                    q.push(self.joints[j].q + self.gauss(noise));
                }
                Sensed {
                    value: Signal::new(self.sensors[i].ty.clone(), q).ok(),
                    jacobians: Vec::new(),
                }
            }
            Source::Position(f) => {
                let kin = &self.frames[f].kin;
                let value = Signal::position(kin.position()).ok();
                let jacobians = self.sensors[i]
                    .maps
                    .iter()
                    .map(|&e| (self.effectors[e].name.clone(), self.columns(f, e, 0)))
                    .collect();
                Sensed { value, jacobians }
            }
            Source::Contact { hand, tips, count } => {
                let tips = &tips[..count];
                let forces: Vec<f64> = tips.iter().map(|&t| self.tip_force(t)).collect();
                let k = CONTACT_STIFFNESS * FINGER_LENGTH;
                let near = forces
                    .iter()
                    .any(|&f| f > -CONTACT_STIFFNESS * CONTACT_RANGE);
                Sensed {
                    value: near
                        .then(|| Signal::new(self.sensors[i].ty.clone(), forces).ok())
                        .flatten(),
                    jacobians: vec![(
                        self.effectors[hand].name.clone(),
                        self.contact_jacobian(hand, tips, k),
                    )],
                }
            }
            Source::Camera { frame, hue } => match self.seen(frame, hue) {
                Some(p) => {
                    let noise = self.config.camera_noise;
                    let (u, v) = image(&self.frames[frame].kin, &p);
                    let (u, v) = (u + self.gauss(noise), v + self.gauss(noise));
                    let value = Signal::new(self.sensors[i].ty.clone(), [u, v]).ok();
                    let jacobians = self.sensors[i]
                        .maps
                        .iter()
                        .map(|&e| {
                            (
                                self.effectors[e].name.clone(),
                                self.image_jacobian(frame, e, &p),
                            )
                        })
                        .collect();
                    Sensed { value, jacobians }
                }
                None => Sensed {
                    value: None,
                    jacobians: Vec::new(),
                },
            },
            Source::Stereo { left, right, hue } => {
                let value = self.triangulate(left, right, hue);
                Sensed {
                    value,
                    jacobians: Vec::new(),
                }
            }
            Source::Collision(e) => {
                let forces: Vec<f64> = self
                    .solids
                    .iter()
                    .filter(|s| s.effector == e)
                    .map(|s| s.force)
                    .collect();
                Sensed {
                    value: Signal::new(self.sensors[i].ty.clone(), forces).ok(),
                    jacobians: Vec::new(),
                }
            }
            Source::Depth { frame, hue } => {
                let value = self.seen(frame, hue).and_then(|p| {
                    let c = self.frames[frame].kin.position().to_owned();
                    let ray = p.coords - c;
                    let noise = self.config.camera_noise;
                    let scale = 1.0 + 0.01 * self.gauss(1.0);
                    let jitter = Vector3::new(0.0, self.gauss(noise), self.gauss(noise));
                    let point =
                        c + ray * scale + self.frames[frame].kin.rotation() * jitter * ray.norm();
                    Signal::position(&point).ok()
                });
                Sensed {
                    value,
                    jacobians: Vec::new(),
                }
            }
        }
    }

    /// The compliant-grasp Jacobian of hand `hand`'s fingertips `tips`: closing any joint of a
    /// finger presses its tip in, `k` per radian (the diagonal for one joint per finger).
    fn contact_jacobian(&self, hand: usize, tips: &[usize], k: f64) -> DMatrix<f64> {
        let joints = &self.effectors[hand].joints;
        DMatrix::from_fn(tips.len(), joints.len(), |r, c| {
            if self.frames[tips[r]].joints.contains(&joints[c]) {
                k
            } else {
                0.0
            }
        })
    }

    /// Rows `row..row+3` of frame `f`'s Jacobian for effector `e`'s joints (zero for joints off
    /// the chain).
    fn columns(&self, f: usize, e: usize, row: usize) -> DMatrix<f64> {
        let frame = &self.frames[f];
        let j = frame.kin.jacobian();
        let joints = &self.effectors[e].joints;
        DMatrix::from_fn(3, joints.len(), |r, c| {
            frame
                .joints
                .iter()
                .position(|&k| k == joints[c])
                .map_or(0.0, |k| j[(row + r, k)])
        })
    }

    /// `d(u, v)/d(effector)` of a world point `p` seen from frame `f`: the point in the camera
    /// frame moves as `-R^T (v_j + w_j x (p - c))` per joint.
    fn image_jacobian(&self, f: usize, e: usize, p: &Point3<f64>) -> DMatrix<f64> {
        let kin = &self.frames[f].kin;
        let rt = kin.rotation().transpose();
        let c = kin.position();
        let pc = rt * (p.coords - c);
        let lin = self.columns(f, e, 0);
        let ang = self.columns(f, e, 3);
        let (x, y, z) = (pc.x, pc.y, pc.z);
        DMatrix::from_fn(2, lin.ncols(), |r, col| {
            let v = Vector3::new(lin[(0, col)], lin[(1, col)], lin[(2, col)]);
            let w = Vector3::new(ang[(0, col)], ang[(1, col)], ang[(2, col)]);
            let d = -(rt * (v + w.cross(&(p.coords - c))));
            if r == 0 {
                // u = -y/x
                -(d.y * x - y * d.x) / (x * x)
            } else {
                -(d.z * x - z * d.x) / (x * x)
            }
        })
    }

    /// [`sees`](Self::sees), computed once per frame and hue in a refresh (the world and the
    /// frames do not move within one).
    fn seen(&mut self, f: usize, hue: &'static str) -> Option<Point3<f64>> {
        if let Some((_, _, p)) = self.seen.iter().find(|(g, h, _)| *g == f && *h == hue) {
            return *p;
        }
        let p = self.sees(f, hue);
        self.seen.push((f, hue, p));
        p
    }

    /// The centre of the nearest object of `hue` that frame `f`'s camera sees: in front, within
    /// the field of view, and not hidden by another body or the robot's solid parts
    /// ([`Sim::sees_body`]).
    fn sees(&self, f: usize, hue: &str) -> Option<Point3<f64>> {
        let kin = &self.frames[f].kin;
        let c = Point3::from(*kin.position());
        let rt = kin.rotation().transpose();
        self.world
            .objects()
            .filter(|b| b.colour().saturation() > SATURATED)
            .filter(|b| b.colour().hue().map(hue_name) == Some(hue))
            .filter_map(|b| {
                let p = Point3::from(b.pose().translation.vector);
                let pc = rt * (p - c);
                let in_view = pc.x > 0.05
                    && (pc.y / pc.x).abs() < HALF_FOV_TAN
                    && (pc.z / pc.x).abs() < HALF_FOV_TAN;
                if !in_view {
                    return None;
                }
                self.sees_body(&c, &p, b).then_some((p, pc.x))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(p, _)| p)
    }

    /// The hue's point triangulated from both cameras' (noisy) image headings.
    fn triangulate(&mut self, left: usize, right: usize, hue: &'static str) -> Option<Signal> {
        let l = self.seen(left, hue)?;
        let r = self.seen(right, hue)?;
        let noise = self.config.camera_noise;
        let heading = |sim: &mut Self, f: usize, p: &Point3<f64>| {
            let (u, v) = image(&sim.frames[f].kin, p);
            let (u, v) = (u + sim.gauss(noise), v + sim.gauss(noise));
            // The camera looks along +x; (u, v) = (-y/x, -z/x).
            let dir = Vector3::new(1.0, -u, -v);
            stereo::heading(&dir)
        };
        let hl = heading(self, left, &l);
        let hr = heading(self, right, &r);
        let poses = [self.frames[left].kin.pose(), self.frames[right].kin.pose()];
        let t = stereo::triangulate([&poses[0], &poses[1]], [hl, hr]).ok()?;
        Signal::position(&t.point.coords).ok()
    }

    /// The contact magnitude at fingertip frame `f`: stiffness times its deepest penetration
    /// into an object; before contact, minus stiffness times the gap to the nearest object,
    /// out to [`CONTACT_RANGE`] (so a closing hand sees its potential fall before it touches);
    /// `-stiffness * range` when nothing is in range.
    fn tip_force(&self, f: usize) -> f64 {
        let pose = self.frames[f].kin.pose();
        let contacts = self
            .world
            .object_contacts(self.tip_shape.as_ref(), &pose, CONTACT_RANGE)
            .unwrap_or_default();
        let gap = contacts
            .iter()
            .map(|(_, c)| c.dist)
            .fold(CONTACT_RANGE, f64::min);
        -CONTACT_STIFFNESS * gap
    }
}

/// `(u, v) = (-y/x, -z/x)` of world point `p` in the camera frame of `kin`.
fn image(kin: &Kinematics, p: &Point3<f64>) -> (f64, f64) {
    let pc = kin.rotation().transpose() * (p.coords - kin.position());
    (-pc.y / pc.x, -pc.z / pc.x)
}
