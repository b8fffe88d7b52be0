//! Schema specs bound to the simulated robots: the robot a spec names, its resources for the
//! spec's checks, and where the spec's episodes put the ball; the two specs shipped in `specs/`
//! (SEARCHTRACK and REACHGRAB), built in.

use cb_actors::Robot;
use cb_actors::contract::{self, QualifyError};
use cb_actors::spec::{Built, SchemaSpec, SpecError};
use cb_services::ResourceSet;

use crate::model::Model;
use crate::sim::{Sim, SimConfig, SimError};
use crate::tasks::Placement;

/// The specs shipped in `specs/`, by name: SEARCHTRACK on Dexter, and REACHGRAB on Dexter's
/// right arm (which uses a stored SEARCHTRACK).
pub const SHIPPED: [(&str, &str); 3] = [
    ("searchtrack", include_str!("../../specs/searchtrack.toml")),
    ("reachgrab", include_str!("../../specs/reachgrab.toml")),
    ("fetch", include_str!("../../specs/fetch.toml")),
];

/// The shipped spec named `name`, if there is one.
pub fn shipped(name: &str) -> Option<SchemaSpec> {
    SHIPPED.iter().find(|(n, _)| *n == name).map(|(_, text)| {
        SchemaSpec::from_toml(text).expect("the shipped specs read (a test checks them)")
    })
}

/// A simulated robot's resources in its default world, named as node `node` serves them
/// (`<node>/<name>`): what a schema transferred onto it is type-checked against.
pub fn robot_resources(model: &Model, node: &str) -> Result<ResourceSet, SpecBindError> {
    let sim = Sim::new(model, model.default_world(), SimConfig::default()).map_err(Box::new)?;
    Ok(contract::qualify(&sim.resources(), node)?)
}

/// A spec checked against the simulated robot it names.
#[derive(Clone, Debug)]
pub struct SimSpec {
    pub model: Model,
    pub built: Built,
    pub placement: Placement,
}

/// Why a spec does not bind to a simulated robot.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SpecBindError {
    #[error(
        "no simulated robot `{name}`: the simulator has {}; for a robot of your own give its \
         description file",
        known.join(", ")
    )]
    Robot { name: String, known: Vec<String> },
    #[error(transparent)]
    Spec(#[from] SpecError),
    #[error(transparent)]
    Sim(#[from] Box<SimError>),
    #[error(transparent)]
    Qualify(#[from] QualifyError),
    #[error(transparent)]
    Bind(#[from] Box<crate::tasks::BindError>),
}

/// The robot named `name`: one of `robots`, or a built-in one.
pub fn robot_named(name: &str, robots: &[Model]) -> Result<Model, SpecBindError> {
    robots
        .iter()
        .find(|m| m.name() == name)
        .cloned()
        .or_else(|| Model::builtin(name))
        .ok_or_else(|| SpecBindError::Robot {
            name: name.to_string(),
            known: robots
                .iter()
                .map(|m| m.name())
                .chain(Model::BUILTIN)
                .map(str::to_string)
                .collect(),
        })
}

/// Checks `spec` against the robot it names (one of `robots`, or a built-in one), in its
/// default world, and builds it.
pub fn bind(spec: &SchemaSpec, robots: &[Model]) -> Result<SimSpec, SpecBindError> {
    let model = robot_named(&spec.robot, robots)?;
    let sim = Sim::new(&model, model.default_world(), SimConfig::default()).map_err(Box::new)?;
    let built = spec.build(&sim.resources())?;
    let placement = match spec.placement {
        Some(p) => Placement {
            x: (p.x[0], p.x[1]),
            y: (p.y[0], p.y[1]),
            z: p.z,
        },
        None => Placement::for_schema(&model, &built.schema).map_err(Box::new)?,
    };
    Ok(SimSpec {
        model,
        built,
        placement,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks;

    fn shipped(name: &str) -> SchemaSpec {
        super::shipped(name).unwrap_or_else(|| panic!("no shipped spec {name}"))
    }

    #[test]
    fn the_built_in_specs_are_the_files_in_specs() {
        for (name, text) in SHIPPED {
            let path = format!("{}/../specs/{name}.toml", env!("CARGO_MANIFEST_DIR"));
            assert_eq!(std::fs::read_to_string(&path).unwrap(), text, "{path}");
            assert!(SchemaSpec::from_toml(text).is_ok(), "{path}");
        }
        assert!(super::shipped("nothing").is_none());
    }

    #[test]
    fn a_robots_resources_are_named_after_the_node() {
        let set = robot_resources(&Model::ubot5(), "ubot5").unwrap();
        assert!(!set.resources().is_empty());
        assert!(
            set.resources()
                .iter()
                .all(|r| r.name.as_str().starts_with("ubot5/"))
        );
    }

    /// The shipped spec files build exactly the schemas and tasks the project learned before
    /// specs existed, so learning them repeats those runs bit for bit.
    #[test]
    fn the_shipped_specs_build_searchtrack_and_reachgrab() {
        let searchtrack = bind(&shipped("searchtrack"), &[]).unwrap();
        assert_eq!(
            searchtrack.built.schema,
            tasks::searchtrack_schema(&Model::dexter(), "left_camera").unwrap()
        );
        assert_eq!(searchtrack.built.task, tasks::searchtrack_task());
        assert_eq!(
            searchtrack.placement,
            Model::dexter().placement(false).unwrap()
        );
        let reachgrab = bind(&shipped("reachgrab"), &[]).unwrap();
        assert_eq!(reachgrab.built.schema, tasks::reachgrab_schema(2).unwrap());
        assert_eq!(reachgrab.built.task, tasks::reachgrab_task());
        assert_eq!(
            reachgrab.placement,
            Model::dexter().placement(true).unwrap()
        );
        // REACHGRAB's model learner shares its dead ends (a ball out of reach).
        let config = reachgrab.built.config;
        assert!(config.share_dead_ends && config.bonus == 2.0, "{config:?}");
    }
}

#[cfg(test)]
mod refusals {
    use super::*;

    const BASE: &str = r#"
name = "mine"
robot = "dexter"
state = ["hooke(left_camera.red, centre, head)"]
goals = ["1"]
[[actions]]
name = "track"
law = "hooke(left_camera.red, centre, head)"
[[references]]
name = "centre"
value = [0.0, 0.0]
"#;

    /// What binding `text` says, as the user reads it.
    fn refused(text: &str) -> String {
        let spec = match SchemaSpec::from_toml(text) {
            Ok(spec) => spec,
            Err(e) => return e.to_string(),
        };
        match bind(&spec, &[]) {
            Ok(_) => panic!("the spec was taken:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    fn has(message: &str, parts: &[&str]) {
        for p in parts {
            assert!(message.contains(p), "`{message}` does not say `{p}`");
        }
    }

    /// The example in docs/SCHEMA_SPEC.md is a spec that builds.
    #[test]
    fn the_documented_example_builds() {
        let path = format!("{}/../docs/SCHEMA_SPEC.md", env!("CARGO_MANIFEST_DIR"));
        let doc = std::fs::read_to_string(path).unwrap();
        let example = doc
            .split("```toml\n")
            .nth(1)
            .and_then(|rest| rest.split("```").next())
            .expect("the document has a TOML example");
        let spec = SchemaSpec::from_toml(example).unwrap();
        assert_eq!(bind(&spec, &[]).unwrap().built.schema.name, "glance");
    }

    #[test]
    fn a_spec_of_ones_own_builds() {
        let built = bind(&SchemaSpec::from_toml(BASE).unwrap(), &[])
            .unwrap()
            .built;
        assert_eq!(built.schema.actions.len(), 1);
        assert_eq!(built.schema.name, "mine");
        assert_eq!(
            built.judge,
            cb_actors::spec::Judge::Reference { episodes: 400 }
        );
    }

    /// An action's time limit and a placement: refused out of range (a backwards range would
    /// have panicked drawing a ball); taken, the placement is stored with the schema, its
    /// episodes use it, a tampered one in a schema file is refused, and a transfer drops it.
    #[test]
    fn action_limits_and_placements_are_checked_and_the_placement_stored() {
        let with = |extra: &str, limit: &str| {
            BASE.replace("goals = [\"1\"]", &format!("goals = [\"1\"]\n{extra}"))
                .replace(
                    "law = \"hooke(left_camera.red, centre, head)\"",
                    &format!("law = \"hooke(left_camera.red, centre, head)\"\n{limit}"),
                )
        };
        for limit in ["limit = 0.0", "limit = -1.0", "limit = 61.0", "limit = nan"] {
            has(
                &refused(&with("", limit)),
                &["action `track`: limit is in simulated seconds"],
            );
        }
        for placement in [
            "placement = { x = [0.9, 0.5], y = [-0.2, 0.2], z = 0.74 }",
            "placement = { x = [0.5, 0.5], y = [-0.2, 0.2], z = 0.74 }",
            "placement = { x = [0.5, 0.9], y = [-0.2, 0.2], z = inf }",
        ] {
            has(&refused(&with(placement, "")), &["placement: "]);
        }
        let text = with(
            "placement = { x = [0.5, 0.6], y = [-0.2, 0.2], z = 0.74 }",
            "limit = 10.0",
        );
        let bound = bind(&SchemaSpec::from_toml(&text).unwrap(), &[]).unwrap();
        let schema = &bound.built.schema;
        assert!(matches!(
            schema.actions[0],
            cb_actors::memory::Action::Law { limit: Some(l), .. } if l == 10.0
        ));
        let stored = schema.placement.expect("stored with the schema");
        assert_eq!(stored.x, [0.5, 0.6]);
        let placement = crate::tasks::Placement::for_schema(&Model::dexter(), schema).unwrap();
        assert_eq!(placement, bound.placement);
        let mut tampered = schema.clone();
        tampered.placement = Some(cb_actors::spec::PlacementSpec {
            x: [0.6, 0.5],
            ..stored
        });
        assert!(
            tampered
                .check()
                .unwrap_err()
                .to_string()
                .contains("placement")
        );
    }

    #[test]
    fn bad_specs_are_refused_before_learning_with_the_reason() {
        // An unknown resource names the robot's.
        has(
            &refused(&BASE.replace(
                "left_camera.red, centre, head)\"]",
                "left_eye.red, centre, head)\"]",
            )),
            &[
                "state[0]",
                "no resource `left_eye.red` on dexter",
                "left_camera.red",
                "right_arm",
            ],
        );
        // An ill-typed law says why and what fits.
        has(
            &refused(&BASE.replace(
                "law = \"hooke(left_camera.red, centre, head)\"",
                "law = \"hooke(left_camera.red, centre, right_hand)\"",
            )),
            &["action `track`", "right_hand"],
        );
        // A reference compared with feedback of two types.
        has(
            &refused(&BASE.replace(
                "law = \"hooke(left_camera.red, centre, head)\"",
                "law = \"hooke(right_hand.position, centre, right_arm)\"",
            )),
            &["reference `centre`", "two types", "position"],
        );
        // A goal over the wrong number of predicates.
        has(
            &refused(&BASE.replace("goals = [\"1\"]", "goals = [\"*1\"]")),
            &["goal `*1`", "2 predicates but the state has 1"],
        );
        has(
            &refused(&BASE.replace("goals = [\"1\"]", "goals = [\"7\"]")),
            &["goal `7`"],
        );
        // A misspelt field is not silently ignored.
        has(
            &refused(&format!("{BASE}\n[learning]\nepisode = 3\n")),
            &["unknown field `episode`"],
        );
        has(
            &refused(&format!("{BASE}\n[learning]\nepisodes = 0\n")),
            &["above zero"],
        );
        has(
            &refused(&format!("{BASE}\n[learning]\nalpha = 2.0\n")),
            &["bad learning parameters"],
        );
        has(
            &refused(&BASE.replace("dexter", "r2d2")),
            &["no simulated robot `r2d2`"],
        );
        has(
            &refused(&BASE.replace("name = \"mine\"", "name = \"../mine\"")),
            &["`../mine` is not a schema name"],
        );
        // No action at all.
        let none = BASE.split("[[actions]]").next().unwrap().to_string()
            + "[[references]]\nname = \"centre\"\nvalue = [0.0, 0.0]\n";
        has(&refused(&none), &["no action"]);
        // A reference nothing types.
        has(
            &refused(&format!(
                "{BASE}\n[[references]]\nname = \"spare\"\nvalue = [1.0]\n"
            )),
            &["reference `spare`", "like"],
        );
        // Assembling: unknown potentials and resources, and a depth out of range.
        let assemble = |body: &str| format!("{BASE}\n[assemble]\n{body}\n");
        has(
            &refused(&assemble(
                "resources = [\"right_arm\"]\npotentials = [\"springy\"]",
            )),
            &["unknown potential `springy`", "hooke"],
        );
        has(
            &refused(&assemble("resources = [\"third_arm\"]")),
            &["assemble.resources", "no resource `third_arm`"],
        );
        has(
            &refused(&assemble("resources = [\"right_arm\"]\ndepth = 9")),
            &["depth must be 1 to 4"],
        );
        // A judge that names an action the schema does not have.
        has(
            &refused(&format!(
                "{BASE}\n[judge]\noptimal = {{ \"-\" = \"dance\" }}\n"
            )),
            &["no action `dance`", "track"],
        );
    }
}
