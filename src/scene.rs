//! Scene files: a world of bodies (and, for `cb plan`, the planning grid) as JSON.
//!
//! ```json
//! {
//!   "bodies": [
//!     {"name": "table", "kind": "obstacle", "shape": {"type": "cuboid", "half_extents": [0.6, 0.6, 0.02]},
//!      "position": [0.5, 0.0, -0.02]},
//!     {"name": "ball", "kind": "object", "shape": {"type": "ball", "radius": 0.03},
//!      "position": [0.45, 0.3, 0.03], "colour": [1.0, 0.1, 0.1]}
//!   ],
//!   "plan": {"min": [-0.2, -0.6, 0.0], "max": [1.0, 0.6, 1.0], "cell": 0.02, "margin": 0.04}
//! }
//! ```
//!
//! Shapes: `cuboid` (`half_extents`), `ball` (`radius`), `capsule` (`half_height`, `radius`,
//! along local z) and `cylinder` (`half_height`, `radius`, along local y). `position` and `rpy`
//! (roll, pitch, yaw in radians, as in URDF) default to zero; `colour` is RGB in [0, 1] (objects
//! only; obstacles are grey). Unknown fields are refused, so a typo is an error, not a silent
//! default. Distances are metres.

use std::path::Path;

use anyhow::{Context, Result};
use cb_services::world::World;
use cb_sim::model::bodies::{BodySpec, world_of};
use serde::Deserialize;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    #[serde(default)]
    bodies: Vec<BodySpec>,
    #[serde(default)]
    plan: Option<PlanSpec>,
}

/// The planning grid of a scene: the box it covers, its cell size and the inflation margin.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanSpec {
    pub min: [f64; 3],
    pub max: [f64; 3],
    pub cell: f64,
    #[serde(default)]
    pub margin: f64,
}

/// A scene as read from a file.
#[derive(Debug)]
pub struct Scene {
    pub world: World,
    pub plan: Option<PlanSpec>,
}

/// Reads and checks a scene file.
pub fn load(path: &Path) -> Result<Scene> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read scene `{}`", path.display()))?;
    parse(&text).with_context(|| format!("scene `{}`", path.display()))
}

/// Parses and checks a scene.
pub fn parse(text: &str) -> Result<Scene> {
    let file: SceneFile = serde_json::from_str(text).context("not a valid scene file")?;
    Ok(Scene {
        world: world_of(&file.bodies)?,
        plan: file.plan,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scene_reads_and_bad_ones_say_why() {
        let good = r#"{"bodies": [
            {"name": "wall", "kind": "obstacle", "shape": {"type": "cuboid", "half_extents": [0.1, 0.5, 0.5]}, "position": [0.5, 0, 0.5]},
            {"name": "ball", "kind": "object", "shape": {"type": "ball", "radius": 0.03}, "position": [1, 0, 0.1], "colour": [1, 0, 0]}],
            "plan": {"min": [0, -1, 0], "max": [1.2, 1, 1], "cell": 0.05, "margin": 0.02}}"#;
        let scene = parse(good).unwrap();
        assert_eq!(scene.world.bodies().len(), 2);
        assert!(scene.plan.is_some());
        let err = |text: &str| format!("{:#}", parse(text).unwrap_err());
        assert!(err("{").contains("not a valid scene file"));
        assert!(err(r#"{"bodys": []}"#).contains("unknown field `bodys`"));
        assert!(err(r#"{"bodies": [{"name": "b", "kind": "object", "shape": {"type": "ball", "radius": -1}}]}"#).contains("body `b`"));
        assert!(
            err(r#"{"bodies": [{"name": "b", "kind": "object", "shape": {"type": "blob"}}]}"#)
                .contains("unknown variant `blob`")
        );
        let twice = r#"{"bodies": [{"name": "b", "kind": "obstacle", "shape": {"type": "ball", "radius": 1}}, {"name": "b", "kind": "obstacle", "shape": {"type": "ball", "radius": 1}}]}"#;
        assert!(err(twice).contains("already exists"));
        assert!(err(r#"{"bodies": [{"name": "b", "kind": "obstacle", "colour": [1,0,0], "shape": {"type": "ball", "radius": 1}}]}"#).contains("no colour"));
        assert!(err(r#"{"bodies": [{"name": "b", "kind": "object", "colour": [2,0,0], "shape": {"type": "ball", "radius": 1}}]}"#).contains("colour component"));
    }

    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config {
            cases: 256,
            rng_seed: proptest::test_runner::RngSeed::Fixed(0x5CE),
            failure_persistence: None,
            ..proptest::test_runner::Config::default()
        })]

        /// Hostile scene files (issue 17): a scene with bytes replaced or cut is read or refused
        /// with a reason, never a panic.
        #[test]
        fn mutated_scenes_are_read_or_refused(
            edits in proptest::collection::vec(
                proptest::prelude::any::<(proptest::sample::Index, u8)>(),
                0..6,
            ),
            cut in 0..SCENE.len() + 1,
        ) {
            let mut bytes = SCENE.as_bytes()[..cut].to_vec();
            for (at, byte) in edits {
                if !bytes.is_empty() {
                    let i = at.index(bytes.len());
                    bytes[i] = byte;
                }
            }
            if let Err(e) = parse(&String::from_utf8_lossy(&bytes)) {
                let reason = format!("{e:#}");
                proptest::prop_assert!(!reason.is_empty());
            }
        }
    }

    const SCENE: &str = include_str!("../models/wall_scene.json");
}
