//! Whether an episode's ball is within the arm's reach: an oracle, so that a schema's success
//! can be reported apart over the placements it could succeed on and the others (the paper's
//! `X1-`: a reach that converges without contact).
//!
//! The oracle knows what the robot does not, the ball's true position. On a noise-free copy of
//! the episode's world it runs Hooke's law from the schema's hand position sensor to that
//! position, by the schema's arm, for [`ORACLE_SECONDS`], and calls the ball reachable when the
//! hand ends within [`REACH_TOLERANCE`] of the ball's centre.

use super::*;

/// How close to the ball's centre the oracle's hand must end, metres.
pub const REACH_TOLERANCE: f64 = 0.02;
/// Simulated seconds the oracle reaches for.
const ORACLE_SECONDS: f64 = 6.0;

/// For each of `seeds`, whether the episode drawn from it puts the ball within reach of the
/// arm `schema` reaches with on `model` (`None` when the schema reaches with none: no
/// controller of it has a link's position as its feedback).
pub fn reachable(
    model: &Model,
    schema: &Schema,
    seeds: &[u64],
) -> Result<Option<Vec<bool>>, BindError> {
    let Some((sensor, arm)) = reach_of(model, schema) else {
        return Ok(None);
    };
    let placement = Placement::for_schema(model, schema)?;
    // Each placement on a simulation of its own: over the cores, as a serial run gives them.
    crate::parallel::over(seeds, crate::parallel::workers(), &|| Ok(()), &|_, seed| {
        reaches(model, &placement, seed, &sensor, &arm)
    })
    .map(Some)
}

/// The first controller of `schema` (its state, then its laws) whose feedback is one of
/// `model`'s link position sensors: that sensor and its effector, local names.
fn reach_of(model: &Model, schema: &Schema) -> Option<(ResourceName, ResourceName)> {
    let is_position = |n: &ResourceName| {
        let local = contract::localize(n, model.name()).ok()?;
        model
            .sensors()
            .iter()
            .any(|s| matches!(s, SensorSpec::Position { name, .. } if name == local.as_str()))
            .then_some(local)
    };
    let states = schema.state.iter().filter_map(|e| match e {
        Element::Controller { controller } => Some(controller.clone()),
        Element::Schema { .. } => None,
    });
    let laws = schema.actions.iter().flat_map(|a| match a {
        Action::Law { law, .. } => law
            .controllers
            .iter()
            .map(|e| e.controller.clone())
            .collect(),
        Action::Schema { .. } => Vec::new(),
    });
    states.chain(laws).find_map(|c| {
        let sensor = is_position(&c.feedback)?;
        let arm = contract::localize(&c.effector, model.name()).ok()?;
        Some((sensor, arm))
    })
}

/// The oracle's reach on the episode drawn from `seed` (see the module documentation).
fn reaches(
    model: &Model,
    placement: &Placement,
    seed: u64,
    sensor: &ResourceName,
    arm: &ResourceName,
) -> Result<bool, BindError> {
    let config = SimConfig {
        seed,
        encoder_noise: 0.0,
        camera_noise: 0.0,
        ..SimConfig::default()
    };
    let mut sim = Sim::new(model, placement.world(model, seed)?, config)?;
    let all = sim.resources();
    let missing = |n: &ResourceName| BindError::Missing {
        schema: "the reach oracle".into(),
        name: n.to_string(),
        robot: model.name().to_string(),
    };
    let mut set = ResourceSet::new();
    for n in [sensor, arm] {
        set.add(all.get(n).ok_or_else(|| missing(n))?.clone())?;
    }
    set.declare_jacobian(sensor, arm)?;
    let ty = all.get(sensor).ok_or_else(|| missing(sensor))?.ty.clone();
    let target = ResourceName::new("oracle.target").expect("a valid name");
    set.add(Resource::new(target.clone(), Role::Reference, ty.clone()))?;
    let text = format!("hooke({sensor}, {target}, {arm})");
    let law = syntax::parse(&text).map_err(|e| BindError::Law {
        schema: "the reach oracle".into(),
        action: text.clone(),
        reason: e.to_string(),
    })?;
    let mut law = BoundLaw::bind(law, &set).map_err(|e| BindError::Law {
        schema: "the reach oracle".into(),
        action: text,
        reason: e.to_string(),
    })?;
    let ball = placement.ball(seed);
    let goal = Signal::new(ty, ball.to_vec()).map_err(|source| BindError::Value {
        schema: "the reach oracle".into(),
        name: target.to_string(),
        source,
    })?;
    let dt = sim.config().dt * STEPS_PER_CYCLE as f64;
    let cycles = (ORACLE_SECONDS / dt).ceil() as usize;
    let mut snapshot = Snapshot::default();
    for _ in 0..cycles {
        snapshot.read_robot(&sim, &set);
        snapshot.set_signal(&target, &goal);
        let Ok(step) = law.step(&snapshot, dt) else {
            return Ok(false);
        };
        for c in &step.commands {
            if sim.command(&c.effector, &c.position).is_err() {
                return Ok(false);
            }
        }
        sim.step(STEPS_PER_CYCLE);
    }
    snapshot.read_robot(&sim, &set);
    let Some(hand) = snapshot.signal(sensor) else {
        return Ok(false);
    };
    let miss: f64 = hand
        .values()
        .iter()
        .zip(ball)
        .map(|(h, b)| (h - b) * (h - b))
        .sum::<f64>()
        .sqrt();
    Ok(miss < REACH_TOLERANCE)
}
