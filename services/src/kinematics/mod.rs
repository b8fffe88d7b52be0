//! Serial kinematic chains: forward kinematics, geometric Jacobians and their derivatives.
//!
//! A [`Chain`] is the path of joints from a base link to a tip link of a [`RobotModel`] (read from
//! URDF). Fixed joints are folded into the origin of the next moving joint when the chain is built,
//! so a cycle of forward kinematics costs two 3x3 products per moving joint and nothing per fixed
//! one. Jacobians are geometric, in the world (base) frame, linear rows first.
//!
//! A joint that mimics another (URDF `<mimic>`: `q = multiplier * q_master + offset`) is not a
//! degree of freedom of its chain: the chain's joints are the masters of its moving joints, each
//! once, in the order they first drive the path (a master off the path, such as the other finger
//! of a gripper, is one of them), and a master's Jacobian column sums the columns of the joints
//! it drives, each times its multiplier.

mod urdf;

pub use urdf::RobotModel;

use serde::{Deserialize, Serialize};

use crate::math::{
    DMatrix, DVector, Isometry3, Jacobian, Matrix3, Rotation3, UnitQuaternion, Vector3,
};

/// Why a kinematic model or query was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum KinematicsError {
    #[error("invalid URDF: {0}")]
    Urdf(String),
    #[error("unknown link `{link}`; the links are: {known}")]
    UnknownLink { link: String, known: String },
    #[error("link `{base}` is not an ancestor of link `{tip}`")]
    NotAncestor { base: String, tip: String },
    #[error("joint `{joint}` is of type {kind}, which a serial chain does not support")]
    UnsupportedJoint { joint: String, kind: String },
    #[error("joint `{joint}` has a zero axis")]
    ZeroAxis { joint: String },
    #[error("joint `{joint}` has lower limit {lower} above upper limit {upper}")]
    BadLimits {
        joint: String,
        lower: f64,
        upper: f64,
    },
    #[error("the chain has {expected} joints, got {got} joint values")]
    JointCount { expected: usize, got: usize },
    #[error("joint value {index} is not finite ({value})")]
    NotFinite { index: usize, value: f64 },
    #[error("joint `{joint}` mimics {reason}")]
    BadMimic { joint: String, reason: String },
}

/// The range a joint may move in.
///
/// **Invariant**: `lower <= upper`, `lower < inf` and `upper > -inf`; either bound may be
/// infinite (continuous joints). Deserializing checks it too.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RangeFields")]
pub struct JointRange {
    lower: f64,
    upper: f64,
}

#[derive(Deserialize)]
struct RangeFields {
    lower: f64,
    upper: f64,
}

impl TryFrom<RangeFields> for JointRange {
    type Error = String;
    fn try_from(f: RangeFields) -> Result<Self, String> {
        JointRange::new(f.lower, f.upper)
            .ok_or_else(|| format!("[{}, {}] is not a joint range", f.lower, f.upper))
    }
}

impl JointRange {
    /// A range; `None` when `lower > upper`, either bound is NaN, or the range is empty at
    /// infinity.
    pub fn new(lower: f64, upper: f64) -> Option<Self> {
        (lower <= upper && lower < f64::INFINITY && upper > f64::NEG_INFINITY)
            .then_some(Self { lower, upper })
    }

    /// No bounds at all.
    pub const UNBOUNDED: Self = Self {
        lower: f64::NEG_INFINITY,
        upper: f64::INFINITY,
    };

    pub fn lower(&self) -> f64 {
        self.lower
    }

    pub fn upper(&self) -> f64 {
        self.upper
    }

    /// Whether both bounds are finite.
    pub fn is_bounded(&self) -> bool {
        self.lower.is_finite() && self.upper.is_finite()
    }

    pub fn clamp(&self, q: f64) -> f64 {
        q.clamp(self.lower, self.upper)
    }
}

/// What a moving joint does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    Revolute,
    Continuous,
    Prismatic,
}

impl JointKind {
    fn rotates(self) -> bool {
        self != Self::Prismatic
    }
}

/// A degree of freedom of a chain, as a user sees it: a moving joint that mimics no other.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointInfo {
    pub name: String,
    pub kind: JointKind,
    pub range: JointRange,
}

/// A rigid transform kept as a rotation matrix and a translation (cheaper to chain than
/// quaternions for the products forward kinematics does).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Frame {
    rot: Matrix3<f64>,
    pos: Vector3<f64>,
}

impl Frame {
    const IDENTITY: Self = Self {
        rot: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        pos: Vector3::new(0.0, 0.0, 0.0),
    };

    fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        Self {
            rot: *Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).matrix(),
            pos: Vector3::from(xyz),
        }
    }

    fn then(&self, next: &Frame) -> Frame {
        Frame {
            rot: self.rot * next.rot,
            pos: self.pos + self.rot * next.pos,
        }
    }
}

/// One moving joint with everything forward kinematics needs precomputed.
///
/// For a revolute joint with origin rotation `R` and unit axis `a` (skew matrix `K`), the rotation
/// of its child frame relative to its parent is `R (c I + s K + (1 - c) a a^T)` (Rodrigues), kept as
/// the three matrices `R`, `R K` and `R a a^T`.
///
/// Its angle (or travel) is `multiplier * q[input] + offset`: `1 * q[i] + 0` for the chain's own
/// joint `i`, the `<mimic>` coefficients for a joint that mimics the chain's joint `input`.
#[derive(Clone, Debug, PartialEq)]
struct Segment {
    origin: Frame,
    rot_k: Matrix3<f64>,
    rot_aa: Matrix3<f64>,
    axis: Vector3<f64>,
    kind: JointKind,
    input: usize,
    multiplier: f64,
    offset: f64,
}

/// A serial chain of moving joints from a base link to a tip link.
///
/// **Invariant**: every segment's `input` is below `joints.len()`; `direct` holds exactly when
/// segment `i` is the chain's joint `i` itself (no mimic joints).
#[derive(Clone, Debug)]
pub struct Chain {
    base: String,
    tip: String,
    joints: Vec<JointInfo>,
    segments: Vec<Segment>,
    tip_offset: Frame,
    direct: bool,
}

/// Forward kinematics and the geometric Jacobian of a chain at one configuration.
///
/// Reused across cycles so that a control step allocates nothing for kinematics.
#[derive(Clone, Debug)]
pub struct Kinematics {
    rotation: Matrix3<f64>,
    position: Vector3<f64>,
    jacobian: Jacobian,
    /// World-frame axis and origin of each moving joint (mimic joints included).
    axes: Vec<Vector3<f64>>,
    origins: Vec<Vector3<f64>>,
    /// With [`Kinematics::keeping_partials`]: the rotation and position the forward pass had
    /// on reaching each segment, and last before the tip offset (one more than the
    /// segments), from which [`Chain::compute_from`] continues a longer chain. Empty otherwise.
    partial: Vec<(Matrix3<f64>, Vector3<f64>)>,
}

impl Kinematics {
    /// A workspace for a chain of `dof` moving joints (a chain with mimic joints resizes it on
    /// its first [`Chain::compute`]; [`Chain::workspace`] is sized for it from the start).
    pub fn new(dof: usize) -> Self {
        Self::sized(dof, dof)
    }

    fn sized(dof: usize, segments: usize) -> Self {
        Self {
            rotation: Matrix3::identity(),
            position: Vector3::zeros(),
            jacobian: Jacobian::zeros(dof),
            axes: vec![Vector3::zeros(); segments],
            origins: vec![Vector3::zeros(); segments],
            partial: Vec::new(),
        }
    }

    /// This workspace, keeping the forward pass's partial transforms too, so that chains
    /// extending its own can continue from it ([`Chain::compute_from`]).
    pub fn keeping_partials(mut self) -> Self {
        self.partial = vec![(Matrix3::identity(), Vector3::zeros()); self.axes.len() + 1];
        self
    }

    /// Whether it was made [`keeping_partials`](Self::keeping_partials).
    pub fn keeps_partials(&self) -> bool {
        !self.partial.is_empty()
    }

    /// The tip pose in the base frame.
    pub fn pose(&self) -> Isometry3<f64> {
        let rot = Rotation3::from_matrix_unchecked(self.rotation);
        Isometry3::from_parts(self.position.into(), rot.into())
    }

    pub fn position(&self) -> &Vector3<f64> {
        &self.position
    }

    /// The world-frame origin of each moving joint, base first (mimic joints included).
    pub fn joint_origins(&self) -> &[Vector3<f64>] {
        &self.origins
    }

    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.rotation
    }

    /// The tip orientation as a unit quaternion (a direct conversion, not an iterative fit).
    pub fn orientation(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(self.rotation))
    }

    /// 6 x dof, linear rows first, world frame.
    pub fn jacobian(&self) -> &Jacobian {
        &self.jacobian
    }

    /// The tip's velocity per unit speed of moving joint `s` of `segments` (before mimic
    /// multipliers), from the axes and origins [`Chain::compute`] left.
    #[inline]
    fn segment_column(&self, segments: &[Segment], s: usize) -> nalgebra::Vector6<f64> {
        let z = self.axes[s];
        if segments[s].kind.rotates() {
            let v = z.cross(&(self.position - self.origins[s]));
            nalgebra::Vector6::new(v.x, v.y, v.z, z.x, z.y, z.z)
        } else {
            nalgebra::Vector6::new(z.x, z.y, z.z, 0.0, 0.0, 0.0)
        }
    }
}

/// Which rows of the Jacobian the manipulability measure is taken over.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ManipulabilityRows {
    /// The translational rows: how well the tip can move in position (the usual choice for reach).
    #[default]
    Position,
    /// All six rows.
    Full,
}

impl Chain {
    fn build(base: String, tip: String, path: Vec<PathJoint>) -> Result<Self, KinematicsError> {
        let mut pending = Frame::IDENTITY;
        let mut joints: Vec<JointInfo> = Vec::new();
        let mut segments = Vec::new();
        for joint in path {
            let origin = pending.then(&joint.origin);
            let Some(kind) = joint.kind else {
                pending = origin;
                continue;
            };
            pending = Frame::IDENTITY;
            let norm = joint.axis.norm();
            if norm.is_nan() || norm <= 1e-12 {
                return Err(KinematicsError::ZeroAxis { joint: joint.name });
            }
            let a = joint.axis / norm;
            let k = Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0);
            let (driver, multiplier, offset) = match joint.mimic {
                Some(m) => (m.master, m.multiplier, m.offset),
                None => (
                    JointInfo {
                        name: joint.name,
                        kind,
                        range: joint.range,
                    },
                    1.0,
                    0.0,
                ),
            };
            let input = match joints.iter().position(|j| j.name == driver.name) {
                Some(i) => i,
                None => {
                    joints.push(driver);
                    joints.len() - 1
                }
            };
            segments.push(Segment {
                rot_k: origin.rot * k,
                rot_aa: origin.rot * (a * a.transpose()),
                origin,
                axis: a,
                kind,
                input,
                multiplier,
                offset,
            });
        }
        let direct = segments.len() == joints.len()
            && segments
                .iter()
                .enumerate()
                .all(|(i, s)| s.input == i && s.multiplier == 1.0 && s.offset == 0.0);
        Ok(Self {
            base,
            tip,
            joints,
            segments,
            tip_offset: pending,
            direct,
        })
    }

    /// This chain with its base link at `pose`: its tip poses, joint axes and Jacobians come
    /// out in the frame `pose` is given in (a robot mounted somewhere in a world).
    pub fn mounted(&self, pose: &Isometry3<f64>) -> Chain {
        let mount = Frame {
            rot: *pose.rotation.to_rotation_matrix().matrix(),
            pos: pose.translation.vector,
        };
        let mut chain = self.clone();
        match chain.segments.first_mut() {
            Some(first) => {
                first.origin = mount.then(&first.origin);
                first.rot_k = mount.rot * first.rot_k;
                first.rot_aa = mount.rot * first.rot_aa;
            }
            None => chain.tip_offset = mount.then(&chain.tip_offset),
        }
        chain
    }

    /// A [`Kinematics`] workspace sized for this chain.
    pub fn workspace(&self) -> Kinematics {
        Kinematics::sized(self.dof(), self.segments.len())
    }

    pub fn base(&self) -> &str {
        &self.base
    }

    pub fn tip(&self) -> &str {
        &self.tip
    }

    /// The number of moving joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    pub fn joints(&self) -> &[JointInfo] {
        &self.joints
    }

    /// The joint ranges, in chain order.
    pub fn ranges(&self) -> Vec<JointRange> {
        self.joints.iter().map(|j| j.range).collect()
    }

    /// Checks that `q` has one finite value per joint.
    pub fn check(&self, q: &[f64]) -> Result<(), KinematicsError> {
        if q.len() != self.dof() {
            return Err(KinematicsError::JointCount {
                expected: self.dof(),
                got: q.len(),
            });
        }
        match q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            Some((index, &value)) => Err(KinematicsError::NotFinite { index, value }),
            None => Ok(()),
        }
    }

    /// Forward kinematics and the Jacobian at `q`, written into `out` (made by
    /// [`Kinematics::new`] with this chain's dof).
    pub fn compute(&self, q: &[f64], out: &mut Kinematics) -> Result<(), KinematicsError> {
        self.check(q)?;
        self.fit(out);
        self.forward_from(q, out, 0, Matrix3::identity(), Vector3::zeros());
        Ok(())
    }

    /// How many leading segments this chain and `other` share, neither with mimic joints: the
    /// same joints from the same base, placed alike (compared bit for bit).
    pub fn shared_prefix(&self, other: &Chain) -> usize {
        if !self.direct || !other.direct || self.base != other.base {
            return 0;
        }
        self.segments
            .iter()
            .zip(&other.segments)
            .take_while(|(a, b)| a == b)
            .count()
    }

    /// [`compute`](Self::compute), continuing from `parent`: the kinematics another chain
    /// left, computed with [`Kinematics::keeping_partials`], whose first `shared` segments
    /// this chain has too ([`shared_prefix`](Self::shared_prefix)) at the same values of `q`.
    /// The shared segments are not computed again, and the result is the same bit for bit.
    /// `shared` is the caller's to get right (at most `shared_prefix`, the values the same);
    /// beyond this chain's segments or the parent's partial transforms (none kept, or fewer),
    /// it computes from the base.
    pub fn compute_from(
        &self,
        q: &[f64],
        out: &mut Kinematics,
        parent: &Kinematics,
        shared: usize,
    ) -> Result<(), KinematicsError> {
        self.check(q)?;
        self.fit(out);
        let fits = self.direct && shared <= self.segments.len();
        let Some(&(rot, pos)) = parent.partial.get(shared).filter(|_| fits) else {
            self.forward_from(q, out, 0, Matrix3::identity(), Vector3::zeros());
            return Ok(());
        };
        out.axes[..shared].copy_from_slice(&parent.axes[..shared]);
        out.origins[..shared].copy_from_slice(&parent.origins[..shared]);
        if !out.partial.is_empty() {
            out.partial[..shared].copy_from_slice(&parent.partial[..shared]);
        }
        self.forward_from(q, out, shared, rot, pos);
        Ok(())
    }

    /// Sizes `out` for this chain (keeping its partial transforms if it kept them).
    #[inline]
    fn fit(&self, out: &mut Kinematics) {
        if out.axes.len() != self.segments.len() || out.jacobian.ncols() != self.dof() {
            let fresh = self.workspace();
            *out = if out.partial.is_empty() {
                fresh
            } else {
                fresh.keeping_partials()
            };
        }
    }

    /// The forward pass from segment `start` on, at rotation `rot` and position `pos`, then the
    /// tip and the Jacobian (`q` checked, `out` sized).
    #[inline(always)]
    fn forward_from(
        &self,
        q: &[f64],
        out: &mut Kinematics,
        start: usize,
        rot: Matrix3<f64>,
        pos: Vector3<f64>,
    ) {
        // Two copies of the pass, so that one that keeps nothing tests nothing per segment.
        if out.partial.len() == self.segments.len() + 1 {
            self.pass::<true>(q, out, start, rot, pos);
        } else {
            self.pass::<false>(q, out, start, rot, pos);
        }
    }

    #[inline(always)]
    fn pass<const KEEP: bool>(
        &self,
        q: &[f64],
        out: &mut Kinematics,
        start: usize,
        mut rot: Matrix3<f64>,
        mut pos: Vector3<f64>,
    ) {
        for (i, seg) in self.segments.iter().enumerate().skip(start) {
            if KEEP {
                out.partial[i] = (rot, pos);
            }
            let qi = if self.direct {
                q[i]
            } else {
                seg.multiplier * q[seg.input] + seg.offset
            };
            pos += rot * seg.origin.pos;
            if seg.kind.rotates() {
                let (s, c) = qi.sin_cos();
                let local = seg.origin.rot * c + seg.rot_k * s + seg.rot_aa * (1.0 - c);
                out.axes[i] = rot * (seg.origin.rot * seg.axis);
                out.origins[i] = pos;
                rot *= local;
            } else {
                rot *= seg.origin.rot;
                let axis = rot * seg.axis;
                out.axes[i] = axis;
                out.origins[i] = pos;
                pos += axis * qi;
            }
        }
        if KEEP {
            out.partial[self.segments.len()] = (rot, pos);
        }
        pos += rot * self.tip_offset.pos;
        rot *= self.tip_offset.rot;
        out.rotation = rot;
        out.position = pos;
        if self.direct {
            for (i, seg) in self.segments.iter().enumerate() {
                let z = out.axes[i];
                let mut col = out.jacobian.column_mut(i);
                if seg.kind.rotates() {
                    let v = z.cross(&(pos - out.origins[i]));
                    col.copy_from_slice(&[v.x, v.y, v.z, z.x, z.y, z.z]);
                } else {
                    col.copy_from_slice(&[z.x, z.y, z.z, 0.0, 0.0, 0.0]);
                }
            }
        } else {
            out.jacobian.fill(0.0);
            for (i, seg) in self.segments.iter().enumerate() {
                let column = out.segment_column(&self.segments, i) * seg.multiplier;
                let mut col = out.jacobian.column_mut(seg.input);
                col += column;
            }
        }
    }

    /// The tip pose at `q`.
    pub fn forward(&self, q: &[f64]) -> Result<Isometry3<f64>, KinematicsError> {
        let mut k = self.workspace();
        self.compute(q, &mut k)?;
        Ok(k.pose())
    }

    /// The geometric Jacobian of the tip at `q` (6 x dof, linear rows first, world frame).
    pub fn jacobian(&self, q: &[f64]) -> Result<Jacobian, KinematicsError> {
        let mut k = self.workspace();
        self.compute(q, &mut k)?;
        Ok(k.jacobian)
    }

    /// `dJ/dq_i` for every joint `i`, from the kinematics at one configuration (analytic: for a
    /// revolute joint `i`, columns at or after `i` turn with `z_i`; columns before it see the tip
    /// move by `J_i`).
    ///
    /// With mimic joints the same holds joint by joint, and a master's derivative sums those of
    /// the joints it drives, each times its multiplier.
    pub fn jacobian_derivatives(&self, k: &Kinematics) -> Vec<Jacobian> {
        let n = self.dof();
        let segments = &self.segments;
        if self.direct {
            let lin = |j: usize| k.jacobian.fixed_view::<3, 1>(0, j).into_owned();
            return (0..n)
                .map(|i| {
                    let mut d = Jacobian::zeros(n);
                    for j in 0..n {
                        if let Some((dv, dw)) = pair_derivative(segments, k, i, j, &lin) {
                            d.column_mut(j)
                                .copy_from_slice(&[dv.x, dv.y, dv.z, dw.x, dw.y, dw.z]);
                        }
                    }
                    d
                })
                .collect();
        }
        let lin = |s: usize| {
            k.segment_column(segments, s)
                .fixed_rows::<3>(0)
                .into_owned()
        };
        (0..n)
            .map(|input| {
                let mut d = Jacobian::zeros(n);
                for (i, si) in segments.iter().enumerate() {
                    if si.input != input {
                        continue;
                    }
                    for (j, sj) in segments.iter().enumerate() {
                        if let Some((dv, dw)) = pair_derivative(segments, k, i, j, &lin) {
                            let scale = si.multiplier * sj.multiplier;
                            let mut col = d.column_mut(sj.input);
                            col +=
                                nalgebra::Vector6::new(dv.x, dv.y, dv.z, dw.x, dw.y, dw.z) * scale;
                        }
                    }
                }
                d
            })
            .collect()
    }

    /// The manipulability `w = sqrt(det(J J^T))` over the chosen rows at `q`, and its gradient
    /// with respect to `q`.
    ///
    /// The gradient is taken through the singular values (`w` is their product, and
    /// `d(sigma_k)/dq_i = u_k^T dJ/dq_i v_k`), so it stays defined at singular configurations
    /// where `w = 0` and the `det`-based formula divides by zero.
    pub fn manipulability(
        &self,
        q: &[f64],
        rows: ManipulabilityRows,
    ) -> Result<(f64, DVector<f64>), KinematicsError> {
        let mut k = self.workspace();
        self.compute(q, &mut k)?;
        let m = match rows {
            ManipulabilityRows::Position => 3,
            ManipulabilityRows::Full => 6,
        };
        let n = self.dof();
        // With more rows than joints J J^T is singular: w is 0 and so is its gradient.
        if m > n {
            return Ok((0.0, DVector::zeros(n)));
        }
        let j = DMatrix::from_fn(m, n, |r, c| k.jacobian[(r, c)]);
        let r = m;
        let svd = j.svd(true, true);
        let (Some(u), Some(vt)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
            unreachable!("SVD was asked for U and V^T")
        };
        let sigma = &svd.singular_values;
        let w: f64 = sigma.iter().take(r).product();
        let derivs = self.jacobian_derivatives(&k);
        let grad = DVector::from_iterator(
            n,
            derivs.iter().map(|dj| {
                let dj = dj.rows(0, m);
                (0..r)
                    .map(|kk| {
                        let others: f64 = (0..r).filter(|&o| o != kk).map(|o| sigma[o]).product();
                        let dsigma =
                            (u.column(kk).transpose() * dj * vt.row(kk).transpose())[(0, 0)];
                        others * dsigma
                    })
                    .sum::<f64>()
            }),
        );
        Ok((w, grad))
    }
}

/// How column `j` of the segments' Jacobian (linear part `lin(j)`) changes with segment `i`'s
/// angle or travel: for a revolute joint `i`, columns at or after `i` turn with `z_i`; columns
/// before it see the tip move by `lin(i)`; `None` where it does not change.
#[inline(always)]
fn pair_derivative(
    segments: &[Segment],
    k: &Kinematics,
    i: usize,
    j: usize,
    lin: &impl Fn(usize) -> Vector3<f64>,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let (zi, zj) = (k.axes[i], k.axes[j]);
    match (
        segments[i].kind.rotates(),
        segments[j].kind.rotates(),
        j >= i,
    ) {
        (true, true, true) => Some((zi.cross(&lin(j)), zi.cross(&zj))),
        (true, false, true) => Some((zi.cross(&zj), Vector3::zeros())),
        (true, true, false) => Some((zj.cross(&lin(i)), Vector3::zeros())),
        (false, true, false) => Some((zj.cross(&zi), Vector3::zeros())),
        _ => None,
    }
}

/// A joint on the path from base to tip, before fixed joints are folded.
#[derive(Clone, Debug)]
struct PathJoint {
    name: String,
    /// `None` for a fixed joint.
    kind: Option<JointKind>,
    origin: Frame,
    axis: Vector3<f64>,
    range: JointRange,
    /// For a joint that mimics another: the chain joint that drives it.
    mimic: Option<Mimic>,
}

/// `q = multiplier * q_master + offset`, with `master` a joint that mimics no other.
#[derive(Clone, Debug)]
struct Mimic {
    master: JointInfo,
    multiplier: f64,
    offset: f64,
}

#[cfg(test)]
mod tests;
