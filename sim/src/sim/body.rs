//! The robot's solid parts in the world: a capsule between two link origins for each
//! [`LinkBody`](crate::model::LinkBody) of an effector. A step that would push one deeper into
//! an obstacle is slid along it: the step's joints move back along the gradient of the body's
//! depth (the contact normal through the link's Jacobian) by the least change that brings it
//! back to its last depth, so the part of the motion along the obstacle's surface stays (a
//! forearm slides along a table's edge). What sliding cannot fix is refused for the effectors
//! that moved it: they stay where they were, their targets stand, so they press again next
//! step. The push is sensed as
//! `<effector>.collision` (`contact(n)`, one force per body: [`CONTACT_STIFFNESS`] times how
//! much deeper the step would have pushed it, 0 when it moved freely), and the bodies occlude
//! the cameras. Objects do not stop them: a hand meets those with its fingertips.

use cb_services::math::{Point3, UnitVector3, Vector3};
use cb_services::world::{Body, Segment};

use super::{CONTACT_STIFFNESS, Sim};

/// Deeper than its last pose by more than this (m) is pushing in.
const DEEPER: f64 = 1e-6;
/// Passes over the solids a step may take: slides, then a check.
const PASSES: usize = 3;

/// One solid part: a capsule from frame `from`'s origin to frame `to`'s.
#[derive(Clone, Debug)]
pub(super) struct Solid {
    /// The effector whose `collision` sensor reports it.
    pub(super) effector: usize,
    pub(super) from: usize,
    pub(super) to: usize,
    pub(super) radius: f64,
    /// The effectors whose joints move it.
    pub(super) movers: Vec<usize>,
    /// How deep it is in an obstacle at its present pose (0 outside every one).
    depth: f64,
    /// This step's refused push, N.
    pub(super) force: f64,
    /// Its depth as measured this step, and after how many changes of the joints.
    measured: Option<(f64, usize)>,
}

impl Solid {
    pub(super) fn new(effector: usize, from: usize, to: usize, radius: f64) -> Self {
        Self {
            effector,
            from,
            to,
            radius,
            movers: Vec::new(),
            depth: 0.0,
            force: 0.0,
            measured: None,
        }
    }
}

impl Sim {
    /// Solid `s` where the frames are now.
    pub(super) fn segment(&self, s: usize) -> Option<Segment> {
        let s = &self.solids[s];
        let a = Point3::from(*self.frames[s.from].kin.position());
        let b = Point3::from(*self.frames[s.to].kin.position());
        Segment::new(&a, &b, s.radius)
    }

    /// How deep solid `s` is in an obstacle now.
    pub(super) fn depth(&self, s: usize) -> f64 {
        self.segment(s)
            .and_then(|seg| seg.penetration(&self.world))
            .map_or(0.0, |(_, d)| d)
    }

    /// Every solid's depth where it is (at the start, when the robot is placed, and when the
    /// world has changed).
    pub(super) fn settle_solids(&mut self) {
        for s in 0..self.solids.len() {
            self.solids[s].depth = self.depth(s);
        }
    }

    /// After the motors moved from `self.before` (every joint's value) and the solids' frames
    /// were computed: slides every solid the motion pushed deeper into an obstacle and refuses
    /// the motion of the effectors that moved one sliding could not fix. The other frames are
    /// the caller's to compute.
    pub(super) fn stop_at_obstacles(&mut self) {
        for s in &mut self.solids {
            s.force = 0.0;
        }
        let moved: Vec<bool> = self
            .effectors
            .iter()
            .map(|e| e.joints.iter().any(|&j| self.joints[j].q != self.before[j]))
            .collect();
        if !moved.iter().any(|m| *m) {
            return;
        }
        let mut stopped = vec![false; self.effectors.len()];
        let moving = |stopped: &[bool], m: usize| moved[m] && !stopped[m];
        // Each solid's depth as last measured this step, and at which change of the joints: a
        // measure is good until the next slide or refusal.
        for s in &mut self.solids {
            s.measured = None;
        }
        let mut changes = 0;
        // A slide moves joints other solids share, so each pass checks them all again; the
        // last pass only refuses.
        for pass in 0..PASSES {
            let (mut slid, mut refused) = (false, false);
            for s in 0..self.solids.len() {
                if !self.solids[s].movers.iter().any(|&m| moving(&stopped, m)) {
                    continue;
                }
                let last = self.solids[s].depth;
                let mut depth = self.depth_after(s, changes);
                if depth > last + DEEPER && pass + 1 < PASSES {
                    self.solids[s].force = CONTACT_STIFFNESS * (depth - last);
                    let joints: Vec<usize> = self.solids[s]
                        .movers
                        .iter()
                        .filter(|&&m| moving(&stopped, m))
                        .flat_map(|&m| self.effectors[m].joints.iter().copied())
                        .collect();
                    depth = self.slide(s, &joints, depth);
                    changes += 1;
                    slid = true;
                }
                self.solids[s].measured = Some((depth, changes));
                if depth > last + DEEPER {
                    self.solids[s].force = CONTACT_STIFFNESS * (depth - last);
                    for &m in &self.solids[s].movers {
                        stopped[m] |= moved[m];
                    }
                    refused = true;
                }
            }
            if refused {
                for (e, _) in stopped.iter().enumerate().filter(|(_, s)| **s) {
                    for &j in &self.effectors[e].joints {
                        self.joints[j].q = self.before[j];
                    }
                }
                self.compute_solid_frames();
                changes += 1;
            }
            if !(slid || refused) {
                break;
            }
        }
        for s in 0..self.solids.len() {
            if !self.solids[s].movers.iter().any(|&m| moved[m]) {
                continue;
            }
            self.solids[s].depth = self.depth_after(s, changes);
        }
    }

    /// Solid `s`'s depth after `changes` changes of the joints this step: as measured, if it was
    /// measured since the last one.
    fn depth_after(&self, s: usize, changes: usize) -> f64 {
        match self.solids[s].measured {
            Some((depth, at)) if at == changes => depth,
            _ => self.depth(s),
        }
    }

    /// The kinematics of the frames at the solids' ends (enough to measure them again).
    pub(super) fn compute_solid_frames(&mut self) {
        let ends = std::mem::take(&mut self.solid_frames);
        self.compute_some(&ends);
        self.solid_frames = ends;
    }

    /// Slides solid `s` out of what its motion pushed it into: moves `joints` back along the
    /// gradient of its depth (the least change that brings it to its last depth, to first
    /// order; twice, for the curvature), leaving the motion along the surface. Returns its
    /// depth then.
    ///
    /// The gradient is the contact normal times the velocity of the deepest point per joint:
    /// the point moves with link `from` (the body is rigid between its two link origins), so
    /// by that frame's Jacobian, `v + w x (p - origin)`.
    fn slide(&mut self, s: usize, joints: &[usize], mut depth: f64) -> f64 {
        let (from, to) = (self.solids[s].from, self.solids[s].to);
        let last = self.solids[s].depth;
        let mut gradient = vec![0.0; joints.len()];
        let deepest = |sim: &Self| {
            sim.segment(s)
                .and_then(|seg| seg.deepest(&sim.world))
                .map(|c| (c.depth, c.point, c.normal))
        };
        let mut contact = deepest(self);
        for _ in 0..2 {
            let Some((_, point, normal)) = contact else {
                break;
            };
            let frame = &self.frames[from];
            let jacobian = frame.kin.jacobian();
            let arm = point.coords - frame.kin.position();
            for (k, &j) in joints.iter().enumerate() {
                gradient[k] = frame
                    .joints
                    .iter()
                    .position(|&f| f == j)
                    .map_or(0.0, |col| {
                        let c = jacobian.column(col);
                        let v = Vector3::new(c[0], c[1], c[2]);
                        let w = Vector3::new(c[3], c[4], c[5]);
                        normal.dot(&(v + w.cross(&arm)))
                    });
            }
            let norm2: f64 = gradient.iter().map(|g| g * g).sum();
            if norm2 < 1e-12 {
                break;
            }
            let back = (depth - last) / norm2;
            for (k, &j) in joints.iter().enumerate() {
                let joint = &mut self.joints[j];
                joint.q = joint.range.clamp(joint.q - back * gradient[k]);
            }
            self.compute_some(&[from, to]);
            contact = deepest(self);
            depth = contact.map_or(0.0, |(d, ..)| d);
            if depth <= last + DEEPER {
                break;
            }
        }
        // The joints moved: every solid is measured again where they are now.
        self.compute_solid_frames();
        depth
    }

    /// Whether a ray from camera point `c` toward `target` reaches `body` before any other body
    /// of the world: its direction and the distance to where it meets `body`.
    fn world_reaches(
        &self,
        c: &Point3<f64>,
        target: &Point3<f64>,
        body: &Body,
    ) -> Option<(UnitVector3, f64)> {
        let dir = UnitVector3::try_new(target - c, 1e-12)?;
        let hit = self.world.cast_ray(c, &dir, (target - c).norm())?;
        (hit.body.name() == body.name()).then_some((dir, hit.distance))
    }

    /// Whether a solid part of the robot is on the ray from `c` along `dir` within `distance`
    /// (the parts the camera sits in do not count).
    fn solid_hides(&self, c: &Point3<f64>, dir: &UnitVector3, distance: f64) -> bool {
        (0..self.solids.len()).any(|s| {
            self.segment(s)
                .is_some_and(|seg| !seg.contains(c) && seg.cast_ray(c, dir, distance).is_some())
        })
    }

    /// Whether the camera at `c` sees `body` (its centre `p`): the ray to its centre reaches it
    /// before any other body of the world and any solid part of the robot. With its centre
    /// hidden by a solid part only, a ray to one of four points well inside its outline that
    /// reaches it will do (a colour blob partly behind an arm is still found, at its centre).
    pub(super) fn sees_body(&self, c: &Point3<f64>, p: &Point3<f64>, body: &Body) -> bool {
        let Some((d, distance)) = self.world_reaches(c, p, body) else {
            return false;
        };
        if !self.solid_hides(c, &d, distance) {
            return true;
        }
        let other = if d.z.abs() < 0.9 {
            Vector3::z()
        } else {
            Vector3::x()
        };
        let u = d.cross(&other).normalize();
        let v = d.cross(&u);
        let inner = 0.7 * body.shape().compute_local_aabb().half_extents().min();
        [u, -u, v, -v].iter().any(|w| {
            self.world_reaches(c, &(p + w * inner), body)
                .is_some_and(|(dir, distance)| !self.solid_hides(c, &dir, distance))
        })
    }
}
