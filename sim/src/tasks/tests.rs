//! SchemaEnv on the direct path and as actor trees, SEARCHTRACK and REACHGRAB learned.

use super::paper::state;
use super::*;
use cb_actors::assembler::{greedy_episode, train};

fn searchtrack_env() -> SchemaEnv {
    SchemaEnv::new(
        &Model::dexter(),
        &searchtrack_schema(&Model::dexter(), "left_camera").unwrap(),
        &|n| Err(MemoryError::Missing(n.to_string())),
        Model::dexter().placement(false).unwrap(),
    )
    .unwrap()
}

/// SEARCHTRACK learned from `seed` for `episodes` on the direct path: its environment and
/// the schema, with what its search remembers.
fn learned_searchtrack(seed: u64, episodes: usize) -> (SchemaEnv, Schema) {
    let mut env = searchtrack_env();
    let (table, _) = train(
        &mut env,
        LearnConfig::default(),
        &searchtrack_task(),
        seed,
        episodes,
        &[],
        &searchtrack_optimal,
        |_, _| {},
    )
    .unwrap();
    let schema = Schema {
        table,
        ..env.with_memory(&searchtrack_schema(&Model::dexter(), "left_camera").unwrap())
    };
    (env, schema)
}

#[test]
fn searchtrack_is_learned_on_dexter_and_repeats_for_a_seed() {
    let task = searchtrack_task();
    let run = |env: &mut SchemaEnv, episodes| {
        train(
            env,
            LearnConfig::default(),
            &task,
            7,
            episodes,
            &[100],
            &searchtrack_optimal,
            |_, _| {},
        )
        .unwrap()
    };
    let mut env = searchtrack_env();
    let (table, curve) = run(&mut env, 8);
    assert!(searchtrack_optimal(&table), "{table:?}");
    assert!(
        curve.episodes_to_optimal_policy().is_some(),
        "{:?}",
        curve.optimal
    );
    assert!(!env.memory()["glance"].is_empty(), "search remembers");
    let first = run(&mut searchtrack_env(), 3);
    let second = run(&mut searchtrack_env(), 3);
    assert_eq!(first, second, "bit for bit");
}

#[test]
fn reachgrab_uses_searchtrack_and_is_learned() {
    let (_, searchtrack) = learned_searchtrack(1, 10);
    let schema = reachgrab_schema(2).unwrap();
    let names: Vec<&str> = schema.actions.iter().map(Action::name).collect();
    assert_eq!(
        names,
        [
            "searchtrack",
            "reach",
            "grab",
            "grab <| reach",
            "reach <| grab"
        ]
    );
    let lookup = |n: &str| {
        (n == "searchtrack")
            .then(|| searchtrack.clone())
            .ok_or_else(|| MemoryError::Missing(n.to_string()))
    };
    let mut env = SchemaEnv::new(
        &Model::dexter(),
        &schema,
        &lookup,
        Model::dexter().placement(true).unwrap(),
    )
    .unwrap();
    let task = reachgrab_task();
    let (table, _) = train(
        &mut env,
        LearnConfig::default(),
        &task,
        3,
        30,
        &[],
        &|_| false,
        |_, _| {},
    )
    .unwrap();
    let all: Vec<usize> = (0..schema.actions.len()).collect();
    assert_eq!(
        table.greedy(&state("X--"), &all),
        Some(0),
        "SEARCHTRACK first"
    );
    let reached = (0..10)
        .filter(|&k| {
            greedy_episode(&mut env, &table, &task, 500 + k)
                .unwrap()
                .reached
        })
        .count();
    assert!(reached >= 5, "{reached} of 10");
}

#[test]
fn episodes_as_actor_trees_are_the_direct_episodes_bit_for_bit() {
    let (mut direct, schema) = learned_searchtrack(2, 8);
    let link = cb_testkit::socket("tasks");
    let mut live = SchemaEnv::with_actors(
        &Model::dexter(),
        &schema,
        &|n| Err(MemoryError::Missing(n.to_string())),
        Model::dexter().placement(false).unwrap(),
        &link,
    )
    .unwrap();
    let task = searchtrack_task();
    let reached = (0..3)
        .filter(|&k| {
            let live = greedy_episode(&mut live, &schema.table, &task, 40 + k).unwrap();
            let direct = greedy_episode(&mut direct, &schema.table, &task, 40 + k).unwrap();
            assert_eq!(live, direct, "the same episode, bit for bit");
            live.reached
        })
        .count();
    assert_eq!(
        reached, 3,
        "every episode through supervisors reached the goal"
    );
    assert!(live.total_steps() > 0);
    drop(live);
}

/// The laws served on the actor-tree path's node now.
fn laws_on(env: &SchemaEnv) -> Vec<String> {
    let live = env.body.live.as_ref().expect("the actor-tree path");
    let filter = cb_runtime::node::Filter {
        kind: Some(ServiceKind::Law.as_str().into()),
        ..Default::default()
    };
    live.rt
        .block_on(live.node.lookup(&filter))
        .unwrap()
        .into_iter()
        .map(|i| i.uri.name.to_string())
        .collect()
}

#[test]
fn an_episode_is_one_supervisor_tree_torn_down_at_its_end() {
    let (_, schema) = learned_searchtrack(2, 8);
    let mut env = SchemaEnv::with_actors(
        &Model::dexter(),
        &schema,
        &|n| Err(MemoryError::Missing(n.to_string())),
        Model::dexter().placement(false).unwrap(),
        &cb_testkit::socket("episode-tree"),
    )
    .unwrap();
    let task = searchtrack_task();
    let episode = greedy_episode(&mut env, &schema.table, &task, 40).unwrap();
    let live = env.body.live.as_mut().unwrap();
    let tree = &live.episode;
    assert_eq!(tree.name(), "episode-1");
    assert_eq!(
        tree.laws(),
        episode.actions as u64,
        "one law supervisor per action of the episode"
    );
    // Each action's supervisor was stopped when its action ended.
    assert_eq!(laws_on(&env), Vec::<String>::new());
    // A supervisor still running when the episode ends is torn down with it.
    let live = env.body.live.as_mut().unwrap();
    let law = syntax::parse("hooke(dexter/head.joints, dexter/glance, dexter/head)").unwrap();
    let (node, config) = (Arc::clone(&live.node), live.config);
    let tree = &mut live.episode;
    live.rt
        .block_on(tree.start_action(node, law, config))
        .unwrap();
    let running = laws_on(&env);
    assert_eq!(running, [format!("episode-1.{}", episode.actions + 1)]);
    env.reset(41).unwrap();
    assert_eq!(
        laws_on(&env),
        Vec::<String>::new(),
        "nothing outlives its episode"
    );
    let live = env.body.live.as_ref().unwrap();
    assert_eq!(live.episode.name(), "episode-2");
}

#[test]
fn a_schema_that_names_what_the_robot_lacks_is_refused() {
    let none = |n: &str| Err(MemoryError::Missing(n.to_string()));
    for (kind, schema, placement, expected) in [
        (
            Model::ubot5(),
            searchtrack_schema(&Model::dexter(), "left_camera").unwrap(),
            Model::ubot5().placement(false).unwrap(),
            "not on node `ubot5`",
        ),
        (
            Model::dexter(),
            reachgrab_schema(2).unwrap(),
            Model::dexter().placement(true).unwrap(),
            "uses `searchtrack`: no schema `searchtrack` in the store",
        ),
    ] {
        let err = SchemaEnv::new(&kind, &schema, &none, placement).unwrap_err();
        assert!(err.to_string().contains(expected), "{err}");
    }
    // Issue 14's defect: a camera name that is not a name panicked, and one the robot lacks
    // was taken.
    for camera in ["no_camera", "left camera!", "head"] {
        let err = searchtrack_schema(&Model::dexter(), camera).unwrap_err();
        assert!(
            err.to_string()
                .contains(&format!("dexter has no camera `{camera}` that sees hues; its cameras: left_camera, right_camera")),
            "{err}"
        );
    }
    assert!(searchtrack_schema(&Model::ubot5(), "camera").is_ok());
    // A schema that uses itself.
    let mut looped = searchtrack_schema(&Model::dexter(), "left_camera").unwrap();
    looped.name = "loop".into();
    looped.actions.push(Action::Schema {
        name: "loop".into(),
    });
    looped.table = Table::new(3);
    let again = looped.clone();
    let err = SchemaEnv::new(
        &Model::dexter(),
        &looped,
        &|_| Ok(again.clone()),
        Model::dexter().placement(false).unwrap(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("too deep"), "{err}");
}

/// REACHGRAB uses SEARCHTRACK, whose head must hold still while the arm reaches: both paths
/// hold a finished law's effectors where they are (as a stopped supervisor does), so learning
/// gives the same episodes and the same table on both.
#[test]
fn reachgrab_learning_as_actor_trees_is_the_direct_learning_bit_for_bit() {
    use cb_actors::assembler::learn_episode;
    use cb_services::learn::Learner;
    let (_, searchtrack) = learned_searchtrack(0, 100);
    let schema = reachgrab_schema(2).unwrap();
    let lookup = |n: &str| {
        (n == "searchtrack")
            .then(|| searchtrack.clone())
            .ok_or_else(|| MemoryError::Missing(n.to_string()))
    };
    let task = reachgrab_task();
    let mut direct = SchemaEnv::new(
        &Model::dexter(),
        &schema,
        &lookup,
        Model::dexter().placement(true).unwrap(),
    )
    .unwrap();
    let mut live = SchemaEnv::with_actors(
        &Model::dexter(),
        &schema,
        &lookup,
        Model::dexter().placement(true).unwrap(),
        &cb_testkit::socket("reachgrab-learning"),
    )
    .unwrap();
    let mut d = Learner::new(schema.actions.len(), LearnConfig::default(), 0).unwrap();
    let mut l = Learner::new(schema.actions.len(), LearnConfig::default(), 0).unwrap();
    // One path after the other, as the `episodes` bench runs them.
    let a: Vec<_> = (0..25)
        .map(|k| learn_episode(&mut direct, &mut d, &task, k).unwrap())
        .collect();
    let b: Vec<_> = (0..25)
        .map(|k| learn_episode(&mut live, &mut l, &task, k).unwrap())
        .collect();
    for k in 0..25 {
        assert_eq!(b[k], a[k], "learning episode {k}: the same, bit for bit");
    }
    assert_eq!(l.table(), d.table());
}

/// The reach oracle: REACHGRAB's placements on Dexter fall both within the right arm's reach and
/// beyond it (its `reach` region spans past the arm), at the ball reset places; a schema that
/// reaches with no arm has no oracle.
#[test]
fn the_reach_oracle_tells_reachable_placements_from_the_others() {
    let model = Model::dexter();
    let schema = reachgrab_schema(1).unwrap();
    let seeds: Vec<u64> = (0..12).collect();
    let within = reachable(&model, &schema, &seeds).unwrap().unwrap();
    assert_eq!(within.len(), seeds.len());
    assert!(within.iter().any(|r| *r), "{within:?}");
    assert!(within.iter().any(|r| !*r), "{within:?}");
    // The same placements as the episodes': the ball the oracle reaches for is the one reset
    // places.
    let placement = Placement::for_schema(&model, &schema).unwrap();
    let world = placement.world(&model, 3).unwrap();
    let at = world.get("red_ball").unwrap().pose().translation.vector;
    assert_eq!([at.x, at.y, at.z], placement.ball(3));
    let st = searchtrack_schema(&model, "left_camera").unwrap();
    assert_eq!(reachable(&model, &st, &[0]).unwrap(), None);
}

/// Reachability in the state, as in the paper (issue 15): once SEARCHTRACK has the ball, a
/// reach toward a ball beyond the arm stops and reads converged without contact (`11-`, the
/// paper's `X1-`: the stall test, since the triangulated ball jitters), and `grab <| reach`
/// toward a ball within reach ends grasped (`111`, the paper's `X11`).
#[test]
fn out_of_reach_reads_x1_and_within_reach_the_composite_grasps() {
    let (_, searchtrack) = learned_searchtrack(1, 10);
    let model = Model::dexter();
    let schema = reachgrab_schema(2).unwrap();
    let lookup = |n: &str| {
        (n == "searchtrack")
            .then(|| searchtrack.clone())
            .ok_or_else(|| MemoryError::Missing(n.to_string()))
    };
    let placement = model.placement(true).unwrap();
    let mut env = SchemaEnv::new(&model, &schema, &lookup, placement).unwrap();
    let seeds: Vec<u64> = (0..12).collect();
    let within = reachable(&model, &schema, &seeds).unwrap().unwrap();
    let beyond = seeds[within
        .iter()
        .position(|r| !*r)
        .expect("a ball beyond reach")];
    let inside = seeds[within.iter().position(|r| *r).expect("a ball within reach")];
    let found = |env: &mut SchemaEnv, seed: u64| {
        env.reset(seed).unwrap();
        let s = env.act(0).unwrap();
        assert_eq!(s, state("1X-"), "SEARCHTRACK found the ball of seed {seed}");
    };
    found(&mut env, beyond);
    assert_eq!(env.act(1).unwrap(), state("11-"), "seed {beyond}: reach");
    found(&mut env, inside);
    assert_eq!(
        env.act(3).unwrap(),
        state("111"),
        "seed {inside}: grab <| reach"
    );
}
