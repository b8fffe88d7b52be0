//! Reading the simulated sensors after a step: encoders, link positions with their Jacobians,
//! fingertip contacts, cameras (what each sees of a hue, with the image Jacobian), stereo
//! triangulation and depth, each with its seeded noise.

use cb_actors::Sensed;
use cb_services::kinematics::Kinematics;
use cb_services::math::{DMatrix, Matrix3, Point3, Vector3};
use cb_services::{ResourceName, Signal, SignalType, stereo};
use rand::Rng;

use super::{
    CONTACT_RANGE, CONTACT_STIFFNESS, Effector, FINGER_LENGTH, HALF_FOV_TAN, MAX_TIPS, SATURATED,
    Sim, Source, hue_name,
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

    /// Reads sensor `i` into `out`, its reading of the step before: values and Jacobians are
    /// written where they were (a reading of the same shape allocates nothing), and are the
    /// same, bit for bit, as a reading made afresh.
    pub(super) fn read_into(&mut self, i: usize, out: &mut Sensed) {
        match self.sensors[i].source {
            Source::Joints(e) => {
                let noise = self.config.encoder_noise;
                let n = self.effectors[e].joints.len();
                self.scratch.clear();
                for k in 0..n {
                    let j = self.effectors[e].joints[k];
                    let q = self.joints[j].q + self.gauss(noise);
                    self.scratch.push(q);
                }
                set_value(&mut out.value, &self.sensors[i].ty, &self.scratch);
                out.jacobians.clear();
            }
            Source::Position(f) => {
                let p = *self.frames[f].kin.position();
                set_value(&mut out.value, &SignalType::Position, p.as_slice());
                let sensor = &self.sensors[i];
                set_jacobians(&mut out.jacobians, &sensor.maps, &self.effectors, |e, m| {
                    self.columns_into(f, e, 0, m)
                });
            }
            Source::Contact { hand, tips, count } => {
                let tips = &tips[..count];
                let mut forces = [0.0; MAX_TIPS];
                for (force, &t) in forces.iter_mut().zip(tips) {
                    *force = self.tip_force(t);
                }
                let forces = &forces[..count];
                let k = CONTACT_STIFFNESS * FINGER_LENGTH;
                let near = forces
                    .iter()
                    .any(|&f| f > -CONTACT_STIFFNESS * CONTACT_RANGE);
                if near {
                    set_value(&mut out.value, &self.sensors[i].ty, forces);
                } else {
                    out.value = None;
                }
                set_jacobians(&mut out.jacobians, &[hand], &self.effectors, |_, m| {
                    self.contact_jacobian_into(hand, tips, k, m)
                });
            }
            Source::Camera { frame, hue } => match self.seen(frame, hue) {
                Some(p) => {
                    let noise = self.config.camera_noise;
                    let (u, v) = image(&self.frames[frame].kin, &p);
                    let (u, v) = (u + self.gauss(noise), v + self.gauss(noise));
                    set_value(&mut out.value, &self.sensors[i].ty, &[u, v]);
                    let sensor = &self.sensors[i];
                    set_jacobians(&mut out.jacobians, &sensor.maps, &self.effectors, |e, m| {
                        self.image_jacobian_into(frame, e, &p, m)
                    });
                }
                None => {
                    out.value = None;
                    out.jacobians.clear();
                }
            },
            Source::Stereo { left, right, hue } => {
                match self.triangulate(left, right, hue) {
                    Some(point) => set_value(&mut out.value, &SignalType::Position, &point),
                    None => out.value = None,
                }
                out.jacobians.clear();
            }
            Source::Collision(e) => {
                self.scratch.clear();
                for s in self.solids.iter().filter(|s| s.effector == e) {
                    self.scratch.push(s.force);
                }
                set_value(&mut out.value, &self.sensors[i].ty, &self.scratch);
                out.jacobians.clear();
            }
            Source::Depth { frame, hue } => {
                let point = self.seen(frame, hue).map(|p| {
                    let c = self.frames[frame].kin.position().to_owned();
                    let ray = p.coords - c;
                    let noise = self.config.camera_noise;
                    let scale = 1.0 + 0.01 * self.gauss(1.0);
                    let jitter = Vector3::new(0.0, self.gauss(noise), self.gauss(noise));
                    c + ray * scale + self.frames[frame].kin.rotation() * jitter * ray.norm()
                });
                match point {
                    Some(point) => {
                        set_value(&mut out.value, &SignalType::Position, point.as_slice())
                    }
                    None => out.value = None,
                }
                out.jacobians.clear();
            }
        }
    }

    /// The compliant-grasp Jacobian of hand `hand`'s fingertips `tips`: closing any joint of a
    /// finger presses its tip in, `k` per radian (the diagonal for one joint per finger).
    fn contact_jacobian_into(&self, hand: usize, tips: &[usize], k: f64, m: &mut DMatrix<f64>) {
        let joints = &self.effectors[hand].joints;
        shape(m, tips.len(), joints.len());
        for c in 0..joints.len() {
            for (r, &tip) in tips.iter().enumerate() {
                m[(r, c)] = if self.frames[tip].joints.contains(&joints[c]) {
                    k
                } else {
                    0.0
                };
            }
        }
    }

    /// Column `c` of effector `e`'s joints in rows `row..row+3` of frame `f`'s Jacobian (zero
    /// for a joint off the chain).
    fn column(&self, f: usize, e: usize, row: usize, c: usize) -> [f64; 3] {
        let frame = &self.frames[f];
        let j = frame.kin.jacobian();
        let joint = self.effectors[e].joints[c];
        match frame.joints.iter().position(|&k| k == joint) {
            Some(k) => [j[(row, k)], j[(row + 1, k)], j[(row + 2, k)]],
            None => [0.0; 3],
        }
    }

    /// Rows `row..row+3` of frame `f`'s Jacobian for effector `e`'s joints (zero for joints off
    /// the chain).
    fn columns_into(&self, f: usize, e: usize, row: usize, m: &mut DMatrix<f64>) {
        let n = self.effectors[e].joints.len();
        shape(m, 3, n);
        for c in 0..n {
            let col = self.column(f, e, row, c);
            for r in 0..3 {
                m[(r, c)] = col[r];
            }
        }
    }

    /// `d(u, v)/d(effector)` of a world point `p` seen from frame `f`: the point in the camera
    /// frame moves as `-R^T (v_j + w_j x (p - c))` per joint.
    fn image_jacobian_into(&self, f: usize, e: usize, p: &Point3<f64>, m: &mut DMatrix<f64>) {
        let kin = &self.frames[f].kin;
        let rt = kin.rotation().transpose();
        let c = kin.position();
        let pc = rt * (p.coords - c);
        let (x, y, z) = (pc.x, pc.y, pc.z);
        let n = self.effectors[e].joints.len();
        shape(m, 2, n);
        for col in 0..n {
            let v = Vector3::from(self.column(f, e, 0, col));
            let w = Vector3::from(self.column(f, e, 3, col));
            let d = -(rt * (v + w.cross(&(p.coords - c))));
            // u = -y/x, v = -z/x
            m[(0, col)] = -(d.y * x - y * d.x) / (x * x);
            m[(1, col)] = -(d.z * x - z * d.x) / (x * x);
        }
    }

    /// [`sees`](Self::sees), computed once per frame and hue in a refresh (the world and the
    /// frames do not move within one).
    fn seen(&mut self, f: usize, hue: &'static str) -> Option<Point3<f64>> {
        if let Some((_, _, p)) = self.seen.iter().find(|(g, h, _)| *g == f && *h == hue) {
            return *p;
        }
        let p = self.sight(f, hue);
        self.seen.push((f, hue, p));
        p
    }

    /// [`Sim::sees`], taken again from the last time frame `f` looked for `hue` while nothing
    /// that decides it has moved since: the camera (its frame's position and rotation, exactly),
    /// the world (no [`Sim::world_mut`] since) and the robot's solid parts (none: they move
    /// with the joints, so a robot with solid parts always looks again).
    fn sight(&mut self, f: usize, hue: &'static str) -> Option<Point3<f64>> {
        if !self.solids.is_empty() {
            return self.sees(f, hue);
        }
        let kin = &self.frames[f].kin;
        let (position, rotation) = (*kin.position(), *kin.rotation());
        let epoch = self.world_epoch;
        let kept = self
            .sights
            .iter()
            .position(|s| s.frame == f && s.hue == hue);
        if let Some(k) = kept
            && let s = &self.sights[k]
            && s.epoch == epoch
            && s.position == position
            && s.rotation == rotation
        {
            return s.point;
        }
        let point = self.sees(f, hue);
        let sight = Sight {
            frame: f,
            hue,
            position,
            rotation,
            epoch,
            point,
        };
        match kept {
            Some(k) => self.sights[k] = sight,
            None => self.sights.push(sight),
        }
        point
    }

    /// The centre of the nearest object of `hue` that frame `f`'s camera sees: in front, within
    /// the field of view, and not hidden by another body or the robot's solid parts
    /// ([`Sim::sees_body`]).
    pub(super) fn sees(&self, f: usize, hue: &str) -> Option<Point3<f64>> {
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
    fn triangulate(&mut self, left: usize, right: usize, hue: &'static str) -> Option<[f64; 3]> {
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
        Some([t.point.x, t.point.y, t.point.z])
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

/// What a camera frame saw of a hue, and where the camera and the world were then (see
/// [`Sim::sight`]).
#[derive(Clone, Debug)]
pub(super) struct Sight {
    pub(super) frame: usize,
    pub(super) hue: &'static str,
    position: Vector3<f64>,
    rotation: Matrix3<f64>,
    epoch: u64,
    pub(super) point: Option<Point3<f64>>,
}

/// `value` set to `values` of type `ty`: in place where it holds a signal of that type, else
/// made; `None` where the values do not check (as `Signal::new(..).ok()` gives).
fn set_value(value: &mut Option<Signal>, ty: &SignalType, values: &[f64]) {
    match value {
        Some(signal) if signal.ty() == ty => {
            if signal.set(values).is_err() {
                *value = None;
            }
        }
        _ => *value = Signal::new(ty.clone(), values).ok(),
    }
}

/// `jacobians` set to one matrix per effector of `maps`, in order, each written by `fill`
/// (effector index, matrix): in place where the entry names the same effector.
fn set_jacobians(
    jacobians: &mut Vec<(ResourceName, DMatrix<f64>)>,
    maps: &[usize],
    effectors: &[Effector],
    mut fill: impl FnMut(usize, &mut DMatrix<f64>),
) {
    jacobians.truncate(maps.len());
    for (k, &e) in maps.iter().enumerate() {
        let name = &effectors[e].name;
        if k == jacobians.len() {
            jacobians.push((name.clone(), DMatrix::zeros(0, 0)));
        } else if jacobians[k].0 != *name {
            jacobians[k].0 = name.clone();
        }
        fill(e, &mut jacobians[k].1);
    }
}

/// `m` made `rows x cols` (its values then all written by the caller).
fn shape(m: &mut DMatrix<f64>, rows: usize, cols: usize) {
    if m.shape() != (rows, cols) {
        *m = DMatrix::zeros(rows, cols);
    }
}

/// `(u, v) = (-y/x, -z/x)` of world point `p` in the camera frame of `kin`.
fn image(kin: &Kinematics, p: &Point3<f64>) -> (f64, f64) {
    let pc = kin.rotation().transpose() * (p.coords - kin.position());
    (-pc.y / pc.x, -pc.z / pc.x)
}
