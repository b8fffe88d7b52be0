//! The collision world: named shapes at poses, on parry3d (`f64`).
//!
//! A [`World`] holds [`Body`]s — *obstacles* (a table, boxes, walls: what a plan must avoid) and
//! *objects* (targets to reach and grasp, with the [`Colour`] a camera finds them by). Shapes are
//! parry's [`SharedShape`]s, so anything parry can represent (compounds, meshes, half-spaces)
//! fits; [`cuboid`], [`ball`], [`capsule`] and [`cylinder`] build the common ones with their
//! dimensions checked. The world answers the queries robots need: the distance from a point to
//! the nearest obstacle, ray casts (cameras), contacts with a probe shape (fingertips), and the
//! occupancy of a planning grid ([`World::occupancy`], see [`Occupancy`] for the rule).
//!
//! Poses are `Isometry3<f64>` in the world frame (parry's `f64` build shares nalgebra 0.34 with
//! the rest of the crate). Body names follow [`ResourceName`]'s rules, so a body can name the
//! sensor that reports it (`red_ball/position`) unchanged.

mod raster;

use parry3d_f64::bounding_volume::{BoundingSphere, BoundingVolume};
use parry3d_f64::query::{self, Contact, PointQuery, Ray, RayCast};
/// The shape type of bodies (parry's), for callers that keep probe shapes.
pub use parry3d_f64::shape::SharedShape;
use parry3d_f64::shape::{Capsule, Shape};

pub use self::raster::{FieldPlanner, Occupancy, RasterError};
use crate::math::{Isometry3, Point3, UnitVector3, Vector3};
use crate::resource::{NameError, ResourceName};

/// Why a shape, a body or a change to the world was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    #[error(transparent)]
    Name(#[from] NameError),
    #[error("{what} must be a finite number above zero, got {value}")]
    Dimension { what: &'static str, value: f64 },
    #[error("the pose of `{name}` is not finite")]
    Pose { name: ResourceName },
    #[error("colour component {component} must be in [0, 1], got {value}")]
    Colour { component: &'static str, value: f64 },
    #[error("a body named `{0}` already exists")]
    Duplicate(ResourceName),
    #[error("no body named `{name}`; the bodies are: {}", .known.join(", "))]
    Unknown { name: String, known: Vec<String> },
    #[error("parry cannot compute this query against the shape of `{0}`")]
    Unsupported(ResourceName),
}

fn dimension(what: &'static str, value: f64) -> Result<f64, WorldError> {
    if value > 0.0 && value.is_finite() {
        Ok(value)
    } else {
        Err(WorldError::Dimension { what, value })
    }
}

/// A box of half-extents `half` along its local axes, centred on its pose.
pub fn cuboid(half: Vector3<f64>) -> Result<SharedShape, WorldError> {
    let hx = dimension("a half-extent", half.x)?;
    let hy = dimension("a half-extent", half.y)?;
    let hz = dimension("a half-extent", half.z)?;
    Ok(SharedShape::cuboid(hx, hy, hz))
}

/// A sphere centred on its pose.
pub fn ball(radius: f64) -> Result<SharedShape, WorldError> {
    Ok(SharedShape::ball(dimension("a radius", radius)?))
}

/// A capsule: the points within `radius` of the segment from `-half_height` to `half_height`
/// along its local `z` axis.
pub fn capsule(half_height: f64, radius: f64) -> Result<SharedShape, WorldError> {
    let h = dimension("a half-height", half_height)?;
    Ok(SharedShape::capsule_z(h, dimension("a radius", radius)?))
}

/// A cylinder standing along its local `y` axis (parry's convention; rotate its pose to stand it
/// along `z`), from `-half_height` to `half_height`.
pub fn cylinder(half_height: f64, radius: f64) -> Result<SharedShape, WorldError> {
    let h = dimension("a half-height", half_height)?;
    Ok(SharedShape::cylinder(h, dimension("a radius", radius)?))
}

/// A capsule between two points in the world frame: the solid part of a robot's link, which
/// moves every step (so it is kept as its two ends, not as a shape at a pose).
#[derive(Clone, Copy, Debug)]
pub struct Segment {
    capsule: Capsule,
}

impl Segment {
    /// The points within `radius` of the segment from `a` to `b`; `None` unless the ends are
    /// finite and the radius is a number above 0.
    pub fn new(a: &Point3<f64>, b: &Point3<f64>, radius: f64) -> Option<Self> {
        let finite = a.iter().chain(b.iter()).all(|v| v.is_finite());
        (finite && radius > 0.0 && radius.is_finite()).then(|| Self {
            capsule: Capsule::new(*a, *b, radius),
        })
    }

    /// Whether `point` is inside it.
    pub fn contains(&self, point: &Point3<f64>) -> bool {
        self.capsule.contains_local_point(point)
    }

    /// How far along a ray from `origin` (unit `direction`) it first meets the capsule, within
    /// `max_distance`; `None` if it does not.
    pub fn cast_ray(
        &self,
        origin: &Point3<f64>,
        direction: &UnitVector3,
        max_distance: f64,
    ) -> Option<f64> {
        let ray = Ray::new(*origin, direction.into_inner());
        self.capsule.cast_local_ray(&ray, max_distance, true)
    }

    /// The deepest obstacle it is inside of and how deep (metres, above 0); `None` when it
    /// touches none. Objects do not count: a hand meets those with its fingertips.
    pub fn penetration<'a>(&self, world: &'a World) -> Option<(&'a Body, f64)> {
        self.deepest(world).map(|c| (c.body, c.depth))
    }

    /// [`penetration`](Self::penetration) with where and along which direction: the deepest
    /// point of the capsule in the obstacle and the unit normal along which moving that point
    /// pushes it deeper. The depth is that of the capsule's deepest point: its radius past the
    /// obstacle's surface when the segment is outside it, and more (the segment's own depth
    /// added) when the segment is inside.
    pub fn deepest<'a>(&self, world: &'a World) -> Option<Penetration<'a>> {
        let identity = Isometry3::identity();
        let aabb = self.capsule.compute_aabb(&identity);
        world
            .obstacles()
            .filter(|b| b.shape.compute_aabb(&b.pose).intersects(&aabb))
            .filter_map(|b| {
                self.convex_penetration(b)
                    .unwrap_or_else(|| self.parry_penetration(b))
            })
            .max_by(|a, b| a.depth.total_cmp(&b.depth))
    }

    /// The penetration into `body` by parry's contact query (any shape parry can measure).
    fn parry_penetration<'a>(&self, body: &'a Body) -> Option<Penetration<'a>> {
        let identity = Isometry3::identity();
        match query::contact(
            &identity,
            &self.capsule,
            &body.pose,
            body.shape.as_ref(),
            0.0,
        ) {
            Ok(Some(c)) if c.dist < 0.0 => Some(Penetration {
                body,
                depth: -c.dist,
                point: c.point1,
                normal: c.normal1.into_inner(),
            }),
            _ => None,
        }
    }

    /// The penetration into a convex body without a general contact query: the signed
    /// distance from the body is convex along the segment, so a golden-section search finds
    /// its least value (to 1e-6 of the segment's length), and its gradient there is the normal.
    /// `None` when the body is not convex or the normal is not defined there (the segment's
    /// nearest point on the body's surface): the caller asks parry then. `Some(None)`: it
    /// touches the body nowhere.
    fn convex_penetration<'a>(&self, body: &'a Body) -> Option<Option<Penetration<'a>>> {
        if !body.shape.is_convex() {
            return None;
        }
        // In the body's frame: one transform, not one per point.
        let a = body.pose.inverse_transform_point(&self.capsule.segment.a);
        let b = body.pose.inverse_transform_point(&self.capsule.segment.b);
        let at = |t: f64| a + (b - a) * t;
        // The surface point nearest `p`, the way to it and the signed distance to it.
        let nearest = |p: &Point3<f64>| {
            let proj = body.shape.project_local_point(p, false);
            let towards = proj.point - p;
            let d = towards.norm();
            (towards, d, if proj.is_inside { -d } else { d })
        };
        let signed = |p: &Point3<f64>| nearest(p).2;
        const GOLDEN: f64 = 0.618_033_988_749_894_9;
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        let (mut x1, mut x2) = (hi - GOLDEN * (hi - lo), lo + GOLDEN * (hi - lo));
        let (mut f1, mut f2) = (signed(&at(x1)), signed(&at(x2)));
        while hi - lo > 1e-6 {
            if f1 <= f2 {
                hi = x2;
                (x2, f2) = (x1, f1);
                x1 = hi - GOLDEN * (hi - lo);
                f1 = signed(&at(x1));
            } else {
                lo = x1;
                (x1, f1) = (x2, f2);
                x2 = lo + GOLDEN * (hi - lo);
                f2 = signed(&at(x2));
            }
        }
        // A least value at an end is approached within the tolerance.
        let c = at((lo + hi) / 2.0);
        let (towards, d, least) = nearest(&c);
        let radius = self.capsule.radius;
        if least >= radius {
            return Some(None);
        }
        if d < 1e-12 {
            return None;
        }
        // Deeper is toward the surface point from outside, away from it from inside.
        let local = if least < 0.0 {
            -towards / d
        } else {
            towards / d
        };
        Some(Some(Penetration {
            body,
            depth: radius - least,
            point: body.pose.transform_point(&(c + local * radius)),
            normal: body.pose.rotation * local,
        }))
    }
}

/// How a [`Segment`] is inside an obstacle.
#[derive(Clone, Copy, Debug)]
pub struct Penetration<'a> {
    pub body: &'a Body,
    /// Metres, above 0.
    pub depth: f64,
    /// The segment's deepest point in the obstacle.
    pub point: Point3<f64>,
    /// Moving `point` along it pushes the segment deeper.
    pub normal: Vector3<f64>,
}

/// A colour, `r`, `g` and `b` in `[0, 1]`.
///
/// **Invariant**: every component is in `[0, 1]` (so never NaN).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Colour {
    rgb: [f64; 3],
}

impl Colour {
    /// Obstacles are grey unless told otherwise: no hue for a camera to find.
    pub const GREY: Colour = Colour {
        rgb: [0.5, 0.5, 0.5],
    };

    pub fn rgb(r: f64, g: f64, b: f64) -> Result<Self, WorldError> {
        for (component, value) in [("r", r), ("g", g), ("b", b)] {
            if !(0.0..=1.0).contains(&value) {
                return Err(WorldError::Colour { component, value });
            }
        }
        Ok(Self { rgb: [r, g, b] })
    }

    /// The fully saturated, fully bright colour of hue `degrees` (any finite angle, wrapped).
    pub fn from_hue(degrees: f64) -> Result<Self, WorldError> {
        if !degrees.is_finite() {
            return Err(WorldError::Colour {
                component: "hue",
                value: degrees,
            });
        }
        let h = degrees.rem_euclid(360.0) / 60.0;
        let x = 1.0 - (h % 2.0 - 1.0).abs();
        let (r, g, b) = match h as u32 {
            0 => (1.0, x, 0.0),
            1 => (x, 1.0, 0.0),
            2 => (0.0, 1.0, x),
            3 => (0.0, x, 1.0),
            4 => (x, 0.0, 1.0),
            _ => (1.0, 0.0, x),
        };
        Self::rgb(r, g, b)
    }

    pub fn components(&self) -> [f64; 3] {
        self.rgb
    }

    /// The HSV hue in degrees, `[0, 360)`; `None` for a grey (no saturation).
    pub fn hue(&self) -> Option<f64> {
        let [r, g, b] = self.rgb;
        let max = r.max(g).max(b);
        let delta = max - r.min(g).min(b);
        if delta <= 0.0 {
            return None;
        }
        let h = if max == r {
            ((g - b) / delta).rem_euclid(6.0)
        } else if max == g {
            (b - r) / delta + 2.0
        } else {
            (r - g) / delta + 4.0
        };
        Some((60.0 * h).rem_euclid(360.0))
    }

    /// The HSV saturation, `[0, 1]` (0 for black and greys).
    pub fn saturation(&self) -> f64 {
        let [r, g, b] = self.rgb;
        let max = r.max(g).max(b);
        if max <= 0.0 {
            0.0
        } else {
            (max - r.min(g).min(b)) / max
        }
    }
}

/// What a body is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum BodyKind {
    /// Something to avoid: it occupies planning grids.
    Obstacle,
    /// Something to reach, find or grasp: it does not occupy planning grids.
    Object,
}

/// A named shape at a pose.
///
/// **Invariant**: the pose is finite.
#[derive(Clone)]
pub struct Body {
    name: ResourceName,
    kind: BodyKind,
    shape: SharedShape,
    pose: Isometry3<f64>,
    colour: Colour,
    /// The shape's bounding sphere, in its own frame: what a query can skip the body by.
    bound: BoundingSphere,
}

impl std::fmt::Debug for Body {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Body")
            .field("name", &self.name)
            .field("kind", &self.kind)
            .field("shape", &self.shape.shape_type())
            .field("pose", &self.pose)
            .field("colour", &self.colour)
            .finish()
    }
}

fn finite_pose(pose: &Isometry3<f64>) -> bool {
    pose.translation.vector.iter().all(|v| v.is_finite())
        && pose.rotation.coords.iter().all(|v| v.is_finite())
}

impl Body {
    fn new(
        name: &str,
        kind: BodyKind,
        shape: SharedShape,
        pose: Isometry3<f64>,
        colour: Colour,
    ) -> Result<Self, WorldError> {
        let name = ResourceName::new(name)?;
        if !finite_pose(&pose) {
            return Err(WorldError::Pose { name });
        }
        let bound = shape.compute_local_bounding_sphere();
        Ok(Self {
            name,
            kind,
            shape,
            pose,
            colour,
            bound,
        })
    }

    /// An obstacle, grey.
    pub fn obstacle(
        name: &str,
        shape: SharedShape,
        pose: Isometry3<f64>,
    ) -> Result<Self, WorldError> {
        Self::new(name, BodyKind::Obstacle, shape, pose, Colour::GREY)
    }

    /// An object of the given colour.
    pub fn object(
        name: &str,
        shape: SharedShape,
        pose: Isometry3<f64>,
        colour: Colour,
    ) -> Result<Self, WorldError> {
        Self::new(name, BodyKind::Object, shape, pose, colour)
    }

    /// The same body painted another colour.
    pub fn with_colour(mut self, colour: Colour) -> Self {
        self.colour = colour;
        self
    }

    pub fn name(&self) -> &ResourceName {
        &self.name
    }

    pub fn kind(&self) -> BodyKind {
        self.kind
    }

    pub fn shape(&self) -> &SharedShape {
        &self.shape
    }

    pub fn pose(&self) -> &Isometry3<f64> {
        &self.pose
    }

    pub fn colour(&self) -> Colour {
        self.colour
    }

    /// The distance from `point` to the body (0 inside it).
    pub fn distance_to_point(&self, point: &Point3<f64>) -> f64 {
        self.shape.distance_to_point(&self.pose, point, true)
    }

    /// Whether `point` is inside the body (or on its boundary).
    pub fn contains_point(&self, point: &Point3<f64>) -> bool {
        self.shape.contains_point(&self.pose, point)
    }
}

/// Where a ray hit a body.
#[derive(Clone, Copy, Debug)]
pub struct RayHit<'a> {
    pub body: &'a Body,
    /// Along the ray from its origin (metres); 0 when the origin is inside the body.
    pub distance: f64,
    pub point: Point3<f64>,
    /// The surface normal there, pointing out of the body.
    pub normal: Vector3<f64>,
}

/// A collision world of named bodies (see the module documentation).
///
/// **Invariant**: body names are distinct.
#[derive(Clone, Debug, Default)]
pub struct World {
    bodies: Vec<Body>,
}

impl World {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a body; refused if one of that name exists.
    pub fn add(&mut self, body: Body) -> Result<(), WorldError> {
        if self.bodies.iter().any(|b| b.name == body.name) {
            return Err(WorldError::Duplicate(body.name));
        }
        self.bodies.push(body);
        Ok(())
    }

    /// Every body, in the order they were added.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    pub fn get(&self, name: &str) -> Option<&Body> {
        self.bodies.iter().find(|b| b.name.as_str() == name)
    }

    pub fn obstacles(&self) -> impl Iterator<Item = &Body> {
        self.bodies.iter().filter(|b| b.kind == BodyKind::Obstacle)
    }

    pub fn objects(&self) -> impl Iterator<Item = &Body> {
        self.bodies.iter().filter(|b| b.kind == BodyKind::Object)
    }

    fn unknown(&self, name: &str) -> WorldError {
        WorldError::Unknown {
            name: name.to_string(),
            known: self.bodies.iter().map(|b| b.name.to_string()).collect(),
        }
    }

    /// Moves a body (an object carried by a hand, a door that opened).
    pub fn set_pose(&mut self, name: &str, pose: Isometry3<f64>) -> Result<(), WorldError> {
        let i = self
            .bodies
            .iter()
            .position(|b| b.name.as_str() == name)
            .ok_or_else(|| self.unknown(name))?;
        if !finite_pose(&pose) {
            return Err(WorldError::Pose {
                name: self.bodies[i].name.clone(),
            });
        }
        self.bodies[i].pose = pose;
        Ok(())
    }

    /// Moves a body to `position`, turned as it was.
    pub fn move_to(&mut self, name: &str, position: Point3<f64>) -> Result<(), WorldError> {
        let pose = self
            .get(name)
            .map(|b| *b.pose())
            .ok_or_else(|| self.unknown(name))?;
        self.set_pose(
            name,
            Isometry3::from_parts(position.coords.into(), pose.rotation),
        )
    }

    /// Removes a body and returns it.
    pub fn remove(&mut self, name: &str) -> Result<Body, WorldError> {
        let i = self
            .bodies
            .iter()
            .position(|b| b.name.as_str() == name)
            .ok_or_else(|| self.unknown(name))?;
        Ok(self.bodies.remove(i))
    }

    /// The nearest obstacle to `point` and the distance to it (0 inside it); `None` without
    /// obstacles.
    pub fn nearest_obstacle(&self, point: &Point3<f64>) -> Option<(&Body, f64)> {
        self.obstacles()
            .map(|b| (b, b.distance_to_point(point)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// The first body (obstacle or object) a ray from `origin` along `direction` meets within
    /// `max_distance`; `None` if it meets none (or `max_distance` is not a number at least 0).
    pub fn cast_ray(
        &self,
        origin: &Point3<f64>,
        direction: &UnitVector3,
        max_distance: f64,
    ) -> Option<RayHit<'_>> {
        if !(max_distance >= 0.0 && origin.iter().all(|v| v.is_finite())) {
            return None;
        }
        let ray = Ray::new(*origin, direction.into_inner());
        self.bodies
            .iter()
            .filter_map(|body| {
                body.shape
                    .cast_ray_and_get_normal(&body.pose, &ray, max_distance, true)
                    .map(|hit| RayHit {
                        body,
                        distance: hit.time_of_impact,
                        point: ray.point_at(hit.time_of_impact),
                        normal: hit.normal,
                    })
            })
            .min_by(|a, b| a.distance.total_cmp(&b.distance))
    }

    /// The contacts of a probe shape at `pose` (a fingertip) with every body within `prediction`
    /// metres of it: parry's contact, the probe first (`dist < 0` is penetration). A prediction that
    /// is not a finite number at least 0 counts as 0.
    pub fn contacts(
        &self,
        probe: &dyn Shape,
        pose: &Isometry3<f64>,
        prediction: f64,
    ) -> Result<Vec<(&Body, Contact)>, WorldError> {
        self.contacts_among(self.bodies.iter(), probe, pose, prediction)
    }

    /// [`contacts`](Self::contacts) with the objects only (what a fingertip feels), the
    /// obstacles not queried at all.
    pub fn object_contacts(
        &self,
        probe: &dyn Shape,
        pose: &Isometry3<f64>,
        prediction: f64,
    ) -> Result<Vec<(&Body, Contact)>, WorldError> {
        self.contacts_among(self.objects(), probe, pose, prediction)
    }

    fn contacts_among<'a>(
        &self,
        bodies: impl Iterator<Item = &'a Body>,
        probe: &dyn Shape,
        pose: &Isometry3<f64>,
        prediction: f64,
    ) -> Result<Vec<(&'a Body, Contact)>, WorldError> {
        let prediction = if prediction >= 0.0 && prediction.is_finite() {
            prediction
        } else {
            0.0
        };
        let mut out = Vec::new();
        let reach = probe.compute_bounding_sphere(pose);
        for body in bodies {
            if clear_of(&reach, body, prediction) {
                continue;
            }
            match query::contact(pose, probe, &body.pose, body.shape.as_ref(), prediction) {
                Ok(Some(contact)) => out.push((body, contact)),
                Ok(None) => {}
                Err(_) => return Err(WorldError::Unsupported(body.name.clone())),
            }
        }
        Ok(out)
    }
}

/// Whether `body` is certainly farther than `prediction` from anything inside `sphere`: the
/// distance between their bounding spheres is, with a margin for rounding (a contact query
/// would find nothing).
fn clear_of(sphere: &BoundingSphere, body: &Body, prediction: f64) -> bool {
    let centre = body.pose * body.bound.center;
    let gap = (centre - sphere.center).norm() - sphere.radius - body.bound.radius;
    gap > prediction + 1e-9 * (1.0 + gap.abs())
}

#[cfg(test)]
mod tests;
