//! `cb learn` and `cb schema`: the developmental assembler from the command line, and the
//! long-term memory it writes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use cb_actors::assembler::{Curve, Environment, greedy_episode, train};
use cb_actors::memory::{Action, Provenance, SCHEMA_VERSION, Schema, SchemaStore};
use cb_actors::{Robot, syntax};
use cb_services::learn::{Algorithm, Epsilon, LearnConfig};
use cb_services::{ControlLaw, ResourceName};
use cb_sim::tasks::{self, SearchTrack};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;

/// Where schemas live unless `--store` says otherwise.
pub const DEFAULT_STORE: &str = "schemas";

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Spec {
    /// SEARCHTRACK on Dexter: saccade to where the red cue was seen before, then track it.
    Searchtrack,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Rule {
    Q,
    Sarsa,
}

#[derive(Debug, Args)]
pub struct LearnArgs {
    /// What to learn.
    spec: Spec,
    /// Independent training runs (seeds 0..N), for the episodes-to-optimal statistics.
    #[arg(long, default_value_t = 20)]
    seeds: u64,
    /// Learning episodes per run.
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// Greedy evaluation episodes after each learning episode.
    #[arg(long, default_value_t = 2)]
    evaluations: u64,
    #[arg(long, value_enum, default_value = "q")]
    algorithm: Rule,
    #[arg(long, default_value_t = 0.5)]
    alpha: f64,
    #[arg(long, default_value_t = 0.9)]
    gamma: f64,
    #[arg(long, default_value_t = 0.7)]
    lambda: f64,
    /// Exploration at the first episode, falling linearly to `--epsilon-end`.
    #[arg(long, default_value_t = 0.3)]
    epsilon: f64,
    #[arg(long, default_value_t = 0.05)]
    epsilon_end: f64,
    /// The schema store (a directory).
    #[arg(long, default_value = DEFAULT_STORE)]
    store: PathBuf,
    /// Where to write the learning curve (SVG) and the policy graph (DOT).
    #[arg(long, default_value = "target/cb-learn")]
    out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// What a learning run produced.
pub struct Learned {
    pub schema: Schema,
    pub curves: Vec<Curve>,
    pub to_optimal: Vec<Option<usize>>,
}

/// Trains `args.seeds` runs of SEARCHTRACK; the schema kept is seed 0's.
pub fn learn_searchtrack(args: &LearnArgs) -> Result<Learned> {
    let config = LearnConfig {
        algorithm: match args.algorithm {
            Rule::Q => Algorithm::QLearning,
            Rule::Sarsa => Algorithm::Sarsa,
        },
        alpha: args.alpha,
        gamma: args.gamma,
        lambda: args.lambda,
        epsilon: Epsilon {
            start: args.epsilon,
            end: args.epsilon_end,
            episodes: u32::try_from(args.episodes).unwrap_or(u32::MAX),
        },
    };
    config.check().context("bad learning parameters")?;
    anyhow::ensure!(
        args.seeds > 0 && args.episodes > 0,
        "--seeds and --episodes must be above zero"
    );
    let task = tasks::searchtrack_task();
    let evaluation: Vec<u64> = (0..args.evaluations).map(|k| 1_000_000 + k).collect();
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(args.seeds * args.episodes as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} episodes ({elapsed})")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_message("learning SEARCHTRACK");
    let mut curves = Vec::new();
    let mut kept = None;
    let mut steps = 0u64;
    let wall = std::time::Instant::now();
    for seed in 0..args.seeds {
        let mut env = SearchTrack::new()?;
        let (table, curve) = train(
            &mut env,
            config,
            &task,
            seed,
            args.episodes,
            &evaluation,
            &tasks::searchtrack_optimal,
            |_, _| bar.inc(1),
        )?;
        steps += env.total_steps();
        if seed == 0 {
            kept = Some(table);
        }
        curves.push(curve);
    }
    bar.finish_and_clear();
    if !args.quiet {
        let simulated = steps as f64 * cb_sim::SimConfig::default().dt;
        eprintln!(
            "{} episodes, {simulated:.0} s simulated in {:.1} s",
            args.seeds * (args.episodes as u64) * (1 + args.evaluations),
            wall.elapsed().as_secs_f64()
        );
    }
    let table = kept.expect("at least one seed");
    let local = |t: &str| -> ControlLaw { syntax::parse(t).expect("the task's laws parse") };
    let schema = Schema {
        version: SCHEMA_VERSION,
        name: "searchtrack".into(),
        state: local("hooke(dexter/left_camera.red, dexter/centre, dexter/head)")
            .controllers
            .into_iter()
            .map(|e| e.controller)
            .collect(),
        actions: vec![
            Action::Law {
                name: "search".into(),
                law: local("hooke(dexter/head.joints, dexter/glance, dexter/head)"),
            },
            Action::Law {
                name: "track".into(),
                law: local("hooke(dexter/left_camera.red, dexter/centre, dexter/head)"),
            },
        ],
        goals: task.goals.clone(),
        references: vec![
            cb_services::Resource::new(
                ResourceName::new("dexter/centre")?,
                cb_services::Role::Reference,
                cb_services::SignalType::Heading {
                    frame: cb_services::signal::HeadingFrame::ImagePlane,
                },
            ),
            cb_services::Resource::new(
                ResourceName::new("dexter/glance")?,
                cb_services::Role::Reference,
                cb_services::SignalType::configuration("dexter.head", 2),
            ),
        ],
        table,
        provenance: Provenance {
            robot: "dexter".into(),
            seed: 0,
            episodes: args.episodes as u64,
            config,
            transferred_from: None,
        },
    };
    let to_optimal = curves
        .iter()
        .map(Curve::episodes_to_optimal_policy)
        .collect();
    Ok(Learned {
        schema,
        curves,
        to_optimal,
    })
}

/// Median, quartiles and range of the runs that reached the optimal policy.
pub fn summary(to_optimal: &[Option<usize>]) -> String {
    let mut reached: Vec<usize> = to_optimal.iter().flatten().copied().collect();
    reached.sort_unstable();
    if reached.is_empty() {
        return format!("no run of {} reached the optimal policy", to_optimal.len());
    }
    let q = |f: f64| reached[((reached.len() - 1) as f64 * f).round() as usize];
    format!(
        "episodes until the greedy policy is optimal, over {} seeds: median {}, quartiles {}..{}, range {}..{}{}",
        to_optimal.len(),
        q(0.5),
        q(0.25),
        q(0.75),
        reached[0],
        reached[reached.len() - 1],
        if reached.len() < to_optimal.len() {
            format!(" ({} runs never did)", to_optimal.len() - reached.len())
        } else {
            String::new()
        }
    )
}

/// `cb learn`.
pub fn learn(args: LearnArgs) -> Result<()> {
    let learned = match args.spec {
        Spec::Searchtrack => learn_searchtrack(&args)?,
    };
    println!("{}", summary(&learned.to_optimal));
    let store = SchemaStore::open(&args.store)?;
    let path = store.save(&learned.schema)?;
    println!("saved {}", path.display());
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let curve = args.out.join(format!("{}-curve.svg", learned.schema.name));
    plot_curves(&learned.curves, &curve)?;
    println!("learning curve: {}", curve.display());
    let dot = args.out.join(format!("{}-policy.dot", learned.schema.name));
    std::fs::write(&dot, policy_dot(&learned.schema))
        .with_context(|| format!("cannot write {}", dot.display()))?;
    println!("policy graph: {}", dot.display());
    Ok(())
}

/// The mean ± sd of the greedy evaluation return over the runs, per episode, as SVG.
pub fn plot_curves(curves: &[Curve], path: &Path) -> Result<()> {
    let n = curves.iter().map(|c| c.returns.len()).max().unwrap_or(0);
    let stats: Vec<(f64, f64)> = (0..n)
        .map(|k| {
            let v: Vec<f64> = curves
                .iter()
                .filter_map(|c| c.returns.get(k).copied())
                .collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
            (mean, var.sqrt())
        })
        .collect();
    let lo = stats.iter().map(|(m, s)| m - s).fold(0.0f64, f64::min) - 0.05;
    let hi = stats.iter().map(|(m, s)| m + s).fold(0.0f64, f64::max) + 0.05;
    let root = SVGBackend::new(path, (720, 420)).into_drawing_area();
    let draw = || -> Result<(), Box<dyn std::error::Error + '_>> {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("greedy return, mean ± sd over {} seeds", curves.len()),
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(1f64..n.max(2) as f64, lo..hi)?;
        chart
            .configure_mesh()
            .x_desc("learning episode")
            .y_desc("return")
            .draw()?;
        let band: Vec<(f64, f64)> = stats
            .iter()
            .enumerate()
            .map(|(k, (m, s))| ((k + 1) as f64, m + s))
            .chain(
                stats
                    .iter()
                    .enumerate()
                    .rev()
                    .map(|(k, (m, s))| ((k + 1) as f64, m - s)),
            )
            .collect();
        chart.draw_series(std::iter::once(Polygon::new(band, BLUE.mix(0.15))))?;
        chart.draw_series(LineSeries::new(
            stats
                .iter()
                .enumerate()
                .map(|(k, (m, _))| ((k + 1) as f64, *m)),
            BLUE.stroke_width(2),
        ))?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", path.display()))
}

/// The greedy policy as a state-transition graph (the paper's Fig. 6): each state with its
/// greedy action, and the observed probabilities of the states it led to.
pub fn policy_dot(schema: &Schema) -> String {
    let mut out = format!("digraph \"{}\" {{\n  rankdir=LR;\n", schema.name);
    let all: Vec<usize> = (0..schema.actions.len()).collect();
    for state in schema.table.values.keys() {
        let goal = schema.goals.iter().any(|g| g == &state.to_string());
        out.push_str(&format!(
            "  \"{state}\" [shape={}];\n",
            if goal { "doublecircle" } else { "circle" }
        ));
        let Some(a) = schema.table.greedy(state, &all) else {
            continue;
        };
        for (next, p) in schema.table.outcomes(state, a) {
            out.push_str(&format!(
                "  \"{state}\" -> \"{next}\" [label=\"{} {p:.2}\"];\n",
                schema.actions[a].name()
            ));
        }
    }
    for g in &schema.goals {
        if !schema.table.values.keys().any(|s| &s.to_string() == g) {
            out.push_str(&format!("  \"{g}\" [shape=doublecircle];\n"));
        }
    }
    out.push_str("}\n");
    out
}

#[derive(Debug, Subcommand)]
pub enum SchemaCommand {
    /// List the stored schemas (and files that do not read, with the reason).
    Ls {
        #[arg(long, default_value = DEFAULT_STORE)]
        store: PathBuf,
    },
    /// Show one schema: its state, actions, greedy policy and provenance.
    Show {
        name: String,
        #[arg(long, default_value = DEFAULT_STORE)]
        store: PathBuf,
        /// The whole file, as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Print a schema's policy graph as DOT.
    Graph {
        name: String,
        #[arg(long, default_value = DEFAULT_STORE)]
        store: PathBuf,
    },
    /// Rebind a schema's resources (`FROM=TO`, repeatable, applied in order; `dexter/*=ubot5/*`
    /// renames a node) and store it under a new name, type-checked against the target robot.
    Transfer {
        name: String,
        /// The new schema's name.
        #[arg(long = "as")]
        new_name: String,
        /// The robot whose resources it must fit.
        #[arg(long, value_enum)]
        robot: crate::live::Robot,
        #[arg(long = "map", value_name = "FROM=TO")]
        maps: Vec<String>,
        #[arg(long, default_value = DEFAULT_STORE)]
        store: PathBuf,
    },
    /// Run a stored SEARCHTRACK schema's greedy policy on fresh episodes, without learning.
    Run {
        name: String,
        #[arg(long, default_value_t = 20)]
        episodes: u64,
        #[arg(long, default_value = DEFAULT_STORE)]
        store: PathBuf,
    },
    /// Delete a schema.
    Rm {
        name: String,
        #[arg(long, default_value = DEFAULT_STORE)]
        store: PathBuf,
    },
}

pub fn schema(command: SchemaCommand) -> Result<()> {
    match command {
        SchemaCommand::Ls { store } => {
            let store = SchemaStore::open(store)?;
            let listed = store.list()?;
            if listed.is_empty() {
                eprintln!("no schemas in {}", store.dir().display());
            }
            for l in listed {
                match l.schema {
                    Ok(s) => println!(
                        "{:<20} {} actions, {} states, robot {}, {} episodes (seed {})",
                        s.name,
                        s.actions.len(),
                        s.table.values.len(),
                        s.provenance.robot,
                        s.provenance.episodes,
                        s.provenance.seed
                    ),
                    Err(e) => println!("{:<20} unreadable: {e}", l.name),
                }
            }
            Ok(())
        }
        SchemaCommand::Show { name, store, json } => {
            let s = SchemaStore::open(store)?.load(&name)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&s)?);
                return Ok(());
            }
            println!("schema {} (format version {})", s.name, s.version);
            let state: Vec<String> = s.state.iter().map(syntax::print_controller).collect();
            println!("state: the predicates of {}", state.join(", "));
            println!("goals: {}", s.goals.join(", "));
            for (i, a) in s.actions.iter().enumerate() {
                match a {
                    Action::Law { name, law } => {
                        println!("action {i} {name}: {}", syntax::print(law))
                    }
                    Action::Schema { name } => println!("action {i}: the schema {name}"),
                }
            }
            let all: Vec<usize> = (0..s.actions.len()).collect();
            for (state, values) in &s.table.values {
                let a = s.table.greedy(state, &all).expect("actions exist");
                println!("in {state}: {} (values {values:.3?})", s.actions[a].name());
            }
            let p = &s.provenance;
            println!(
                "learned on {} from seed {} in {} episodes ({:?}){}",
                p.robot,
                p.seed,
                p.episodes,
                p.config.algorithm,
                p.transferred_from
                    .as_ref()
                    .map(|f| format!(", transferred from {f}"))
                    .unwrap_or_default()
            );
            Ok(())
        }
        SchemaCommand::Graph { name, store } => {
            let s = SchemaStore::open(store)?.load(&name)?;
            print!("{}", policy_dot(&s));
            Ok(())
        }
        SchemaCommand::Transfer {
            name,
            new_name,
            robot,
            maps,
            store,
        } => {
            let store = SchemaStore::open(store)?;
            let s = store.load(&name)?;
            let (kind, node) = match robot {
                crate::live::Robot::Dexter => (cb_sim::RobotKind::Dexter, "dexter"),
                crate::live::Robot::Ubot5 => (cb_sim::RobotKind::Ubot5, "ubot5"),
            };
            let map = parse_maps(&maps, &s.bindings())?;
            let resources = robot_resources(kind, node)?;
            let t = s.transfer(&new_name, &map, &resources)?;
            let path = store.save(&t)?;
            println!("saved {} ({} -> {})", path.display(), name, new_name);
            Ok(())
        }
        SchemaCommand::Run {
            name,
            episodes,
            store,
        } => {
            let s = SchemaStore::open(store)?.load(&name)?;
            let seeds: Vec<u64> = (0..episodes).map(|k| 2_000_000 + k).collect();
            let rate = evaluate_searchtrack(&s, &seeds)?;
            println!(
                "{name}: reached its goal in {:.0}% of {episodes} episodes",
                rate * 100.0
            );
            Ok(())
        }
        SchemaCommand::Rm { name, store } => {
            SchemaStore::open(store)?.remove(&name)?;
            println!("removed {name}");
            Ok(())
        }
    }
}

/// `FROM=TO` pairs; `a/*=b/*` renames every binding on node `a` to node `b`.
fn parse_maps(
    maps: &[String],
    bindings: &[ResourceName],
) -> Result<BTreeMap<ResourceName, ResourceName>> {
    let mut out = BTreeMap::new();
    for m in maps {
        let (from, to) = m
            .split_once('=')
            .with_context(|| format!("--map `{m}`: write FROM=TO"))?;
        if let (Some(f), Some(t)) = (from.strip_suffix("/*"), to.strip_suffix("/*")) {
            for b in bindings {
                if let Some(rest) = b.as_str().strip_prefix(&format!("{f}/")) {
                    out.insert(b.clone(), ResourceName::new(format!("{t}/{rest}"))?);
                }
            }
            continue;
        }
        out.insert(ResourceName::new(from)?, ResourceName::new(to)?);
    }
    // Later pairs apply to earlier results: `a/*=b/*` then `b/x=b/y` sends `a/x` to `b/y`.
    let snapshot = out.clone();
    for v in out.values_mut() {
        for _ in 0..snapshot.len() {
            match snapshot.get(v) {
                Some(next) if next != v => *v = next.clone(),
                _ => break,
            }
        }
    }
    Ok(out)
}

/// The target robot's resources under `<node>/<name>`.
fn robot_resources(kind: cb_sim::RobotKind, node: &str) -> Result<cb_services::ResourceSet> {
    let sim = cb_sim::Sim::new(kind, kind.default_world(), cb_sim::SimConfig::default())?;
    let own = sim.resources();
    let mut set = cb_services::ResourceSet::new();
    let full = |n: &ResourceName| ResourceName::new(format!("{node}/{n}"));
    for r in own.resources() {
        set.add(cb_services::Resource::new(
            full(&r.name)?,
            r.role,
            r.ty.clone(),
        ))?;
    }
    for s in own.resources() {
        for e in own.resources() {
            if own.maps(&s.name, &e.name) {
                set.declare_jacobian(&full(&s.name)?, &full(&e.name)?)?;
            }
        }
    }
    if set.resources().is_empty() {
        bail!("the robot has no resources");
    }
    Ok(set)
}

/// Runs a stored SEARCHTRACK schema's greedy policy (on the camera it is bound to) on fresh
/// episodes; the fraction that reached the goal.
pub fn evaluate_searchtrack(schema: &Schema, seeds: &[u64]) -> Result<f64> {
    let camera = schema
        .state
        .first()
        .and_then(|c| c.feedback.as_str().split('/').nth(1))
        .and_then(|s| s.strip_suffix(".red"))
        .context("not a SEARCHTRACK schema: its state is not a camera's red cue")?;
    let mut env = SearchTrack::with_camera(camera)?;
    anyhow::ensure!(
        schema.actions.len() == env.actions(),
        "not a SEARCHTRACK schema"
    );
    let task = tasks::searchtrack_task();
    let mut reached = 0;
    for &s in seeds {
        reached += usize::from(greedy_episode(&mut env, &schema.table, &task, s)?.reached);
    }
    Ok(reached as f64 / seeds.len().max(1) as f64)
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Training runs (seeds) for the statistics.
    #[arg(long, default_value_t = 20)]
    seeds: u64,
    /// Where the schemas, the learning curve and the policy graph go.
    #[arg(long, default_value = "target/cb-demo")]
    out: PathBuf,
}

/// `cb demo`: Dexter learns SEARCHTRACK over many seeds, stores it, transfers it to its other
/// camera and runs it there without retraining, shows that a transfer to uBot-5 is refused by
/// type, and writes the plots.
pub fn demo(args: DemoArgs) -> Result<()> {
    let started = std::time::Instant::now();
    let store_dir = args.out.join("schemas");
    let learn = LearnArgs {
        spec: Spec::Searchtrack,
        seeds: args.seeds,
        episodes: 20,
        evaluations: 2,
        algorithm: Rule::Q,
        alpha: 0.5,
        gamma: 0.9,
        lambda: 0.7,
        epsilon: 0.3,
        epsilon_end: 0.05,
        store: store_dir.clone(),
        out: args.out.clone(),
        quiet: false,
    };
    println!(
        "1. simulated Dexter learns SEARCHTRACK (search: saccade to where red was seen; track: centre it)"
    );
    self::learn(learn)?;
    let store = SchemaStore::open(&store_dir)?;
    let schema = store.load("searchtrack")?;
    let seeds: Vec<u64> = (0..20).map(|k| 3_000_000 + k).collect();
    let rate = evaluate_searchtrack(&schema, &seeds)?;
    println!(
        "   its greedy policy reaches the goal in {:.0}% of 20 fresh episodes",
        rate * 100.0
    );
    println!("2. transfer to the right camera (type-checked substitution), run without retraining");
    let map = parse_maps(
        &["dexter/left_camera.red=dexter/right_camera.red".into()],
        &schema.bindings(),
    )?;
    let resources = robot_resources(cb_sim::RobotKind::Dexter, "dexter")?;
    let right = schema.transfer("searchtrack_right", &map, &resources)?;
    store.save(&right)?;
    let rate = evaluate_searchtrack(&right, &seeds)?;
    println!(
        "   searchtrack_right reaches the goal in {:.0}% of 20 fresh episodes",
        rate * 100.0
    );
    println!("3. transfer to uBot-5's camera and head");
    let map = parse_maps(
        &[
            "dexter/*=ubot5/*".into(),
            "ubot5/left_camera.red=ubot5/camera.red".into(),
        ],
        &schema.bindings(),
    )?;
    let resources = robot_resources(cb_sim::RobotKind::Ubot5, "ubot5")?;
    match schema.transfer("searchtrack_ubot5", &map, &resources) {
        Ok(t) => {
            store.save(&t)?;
            println!("   stored searchtrack_ubot5");
        }
        Err(e) => println!("   refused by the type check: {e}"),
    }
    println!(
        "done in {:.1} s: schemas in {}, plots in {}",
        started.elapsed().as_secs_f64(),
        store_dir.display(),
        args.out.display()
    );
    Ok(())
}
