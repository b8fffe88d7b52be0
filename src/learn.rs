//! `cb learn` and `cb schema`: the developmental assembler from the command line, and the
//! long-term memory it writes.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use cb_actors::assembler::Curve;
use cb_actors::graph::{policy_dot, policy_svg};
use cb_actors::memory::{Action, Element, MemoryError, Schema, SchemaStore};
use cb_actors::spec::{AlgorithmSpec, SchemaSpec};
use cb_actors::syntax;
use cb_services::State;
use cb_sim::demo::{DemoConfig, Event};
use cb_sim::learning::{self, Learned, Progress, summary};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;

/// Where schemas live unless `--store` says otherwise.
pub const DEFAULT_STORE: &str = "schemas";

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
pub enum Shipped {
    /// SEARCHTRACK on Dexter: saccade to where the red cue was seen before, then track it
    /// (`specs/searchtrack.toml`).
    Searchtrack,
    /// REACHGRAB on Dexter's right arm and hand, using the stored SEARCHTRACK as an action
    /// (`specs/reachgrab.toml`).
    Reachgrab,
    /// FETCH on uBot-5: drive to a ball beyond reach, then the REACHGRAB transferred onto it
    /// (`specs/fetch.toml`; `cb demo` stores `reachgrab_ubot5`).
    Fetch,
}

impl Shipped {
    fn spec(self) -> SchemaSpec {
        let name = match self {
            Self::Searchtrack => "searchtrack",
            Self::Reachgrab => "reachgrab",
            Self::Fetch => "fetch",
        };
        cb_sim::specs::shipped(name).expect("a shipped spec")
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Rule {
    Q,
    Sarsa,
    Model,
}

/// `cb learn`: a spec (shipped or a file), with any of its learning settings overridden.
#[derive(Debug, Args)]
pub struct LearnArgs {
    /// A schema shipped with the project (REACHGRAB needs a stored SEARCHTRACK).
    #[arg(conflicts_with = "spec", required_unless_present = "spec")]
    shipped: Option<Shipped>,
    /// A schema spec file (TOML, or JSON when it ends in `.json`; docs/SCHEMA_SPEC.md).
    #[arg(long, value_name = "FILE")]
    spec: Option<PathBuf>,
    #[command(flatten)]
    settings: Settings,
    /// The schema store (a directory).
    #[arg(long, default_value = DEFAULT_STORE)]
    store: PathBuf,
    /// Where to write the learning curve (SVG) and the policy graph (DOT and SVG).
    #[arg(long, default_value = "target/cb-learn")]
    out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Run every episode on the direct path (each law stepped on the simulation by function
    /// calls) rather than as an actor tree (the robot served on a node, each episode a
    /// supervisor tree, each law a supervisor torn down when its action ends): the same
    /// learning, bit for bit, faster.
    #[arg(long)]
    direct: bool,
    /// Learn on that node's learner (`cb sim ... --store DIR` serves one) rather than here,
    /// watching its progress; the schema goes to that node's store.
    #[arg(long, value_name = "NODE")]
    on: Option<String>,
    /// The description file of the robot the spec names, when it is a robot of your own.
    #[command(flatten)]
    robot_file: crate::live::RobotFile,
    #[command(flatten)]
    net: crate::live::Net,
}

/// Settings that override the spec's.
#[derive(Debug, Default, Args)]
pub struct Settings {
    /// Independent training runs (seeds FIRST..FIRST+N), for the episodes-to-optimal statistics.
    #[arg(long)]
    seeds: Option<u64>,
    /// The first seed (runs on seeds the tuning never saw: `--first-seed 1000`).
    #[arg(long)]
    first_seed: Option<u64>,
    /// Learning episodes per run.
    #[arg(long)]
    episodes: Option<usize>,
    /// Greedy evaluation episodes after each learning episode.
    #[arg(long)]
    evaluations: Option<u64>,
    /// The deepest subject-to composition of an assembled action space (1: one controller at a
    /// time).
    #[arg(long)]
    depth: Option<usize>,
    #[arg(long, value_enum)]
    algorithm: Option<Rule>,
    /// The step size (with averaging, its floor).
    #[arg(long)]
    alpha: Option<f64>,
    /// A constant step size `alpha`, rather than `max(alpha, 1/visits)` (sample averages first).
    #[arg(long)]
    constant_step: bool,
    /// The value of an action not yet tried (above the goal's reward: optimism, which tries
    /// each action once wherever the policy goes).
    #[arg(long, allow_negative_numbers = true)]
    initial: Option<f64>,
    #[arg(long)]
    gamma: Option<f64>,
    #[arg(long)]
    lambda: Option<f64>,
    /// Exploration at the first episode, falling linearly to `--epsilon-end`.
    #[arg(long)]
    epsilon: Option<f64>,
    #[arg(long)]
    epsilon_end: Option<f64>,
    /// The model learner's exploration bonus: it acts on values raised by BONUS/sqrt(n) for an
    /// action taken n times (`--algorithm model`).
    #[arg(long)]
    bonus: Option<f64>,
    /// Whether the model learner takes the chance of a dead end in a state from every action
    /// that met one there, while their counts agree (`--algorithm model`; another
    /// `--algorithm` turns it off).
    #[arg(long, value_name = "BOOL")]
    share_dead_ends: Option<bool>,
    /// Episodes of the long run whose model's optimal values judge the runs (for a spec with
    /// no known optimal policy).
    #[arg(long)]
    reference_episodes: Option<usize>,
}

impl Settings {
    fn apply(&self, spec: &mut SchemaSpec) -> Result<()> {
        let l = &mut spec.learning;
        macro_rules! set {
            ($($field:ident),*) => { $(if let Some(v) = self.$field { l.$field = v; })* };
        }
        set!(
            seeds,
            first_seed,
            episodes,
            evaluations,
            alpha,
            initial,
            gamma,
            lambda,
            epsilon,
            epsilon_end,
            bonus,
            share_dead_ends
        );
        if let Some(a) = self.algorithm {
            l.algorithm = match a {
                Rule::Q => AlgorithmSpec::Q,
                Rule::Sarsa => AlgorithmSpec::Sarsa,
                Rule::Model => AlgorithmSpec::Model,
            };
            // Sharing dead ends is the model learner's: another learner asked for goes without
            // it, unless it is asked for too (and refused).
            if a != Rule::Model && self.share_dead_ends.is_none() {
                l.share_dead_ends = false;
            }
        }
        if self.constant_step {
            l.averaging = false;
        }
        if let Some(n) = self.reference_episodes {
            spec.judge.reference_episodes = n;
        }
        if let Some(depth) = self.depth {
            match &mut spec.assemble {
                Some(a) => a.depth = depth,
                None => bail!("--depth: `{}` assembles no actions", spec.name),
            }
        }
        Ok(())
    }
}

/// Reads a spec file: TOML, or JSON for a `.json` file.
pub fn read_spec(path: &Path) -> Result<SchemaSpec> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let spec = if path.extension().is_some_and(|e| e == "json") {
        SchemaSpec::from_json(&text)
    } else {
        SchemaSpec::from_toml(&text)
    };
    spec.with_context(|| path.display().to_string())
}

/// A learning run's progress bar and notes on stderr (nothing when quiet).
struct LearnBar {
    bar: ProgressBar,
    quiet: bool,
    wall: std::time::Instant,
    episodes: u64,
}

impl LearnBar {
    fn start(spec: &SchemaSpec, quiet: bool) -> Self {
        let l = spec.learning;
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(l.seeds * l.episodes as u64)
        };
        bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} episodes ({elapsed})")
                .expect("a valid template")
                .progress_chars("=> "),
        );
        bar.set_message(format!("learning {}", spec.name.to_uppercase()));
        Self {
            bar,
            quiet,
            wall: std::time::Instant::now(),
            episodes: l.seeds * (l.episodes as u64) * (1 + l.evaluations),
        }
    }

    fn progress(&self, p: &Progress<'_>) {
        match p {
            Progress::Episode { .. } => self.bar.inc(1),
            Progress::Reference {
                episodes,
                judged_in,
            } => {
                if !self.quiet {
                    let names: Vec<String> = judged_in.iter().map(State::to_string).collect();
                    self.bar.suspend(|| {
                        eprintln!(
                            "reference: the model of {episodes} episodes (Q-learning, epsilon 0.3); the policy is judged in {}",
                            names.join(", ")
                        )
                    });
                }
            }
        }
    }

    fn finish(&self, learned: &Learned) {
        self.bar.finish_and_clear();
        if !self.quiet {
            let simulated = learned.steps as f64 * cb_sim::SimConfig::default().dt;
            eprintln!(
                "{} episodes, {simulated:.0} s simulated in {:.1} s",
                self.episodes,
                self.wall.elapsed().as_secs_f64()
            );
        }
    }
}

/// Learns `spec` with a progress bar (unless `quiet`), the schemas it uses from `store`.
pub fn learn_schema(
    spec: &SchemaSpec,
    robots: &[cb_sim::Model],
    store: &SchemaStore,
    quiet: bool,
    actors: bool,
) -> Result<Learned> {
    let bar = LearnBar::start(spec, quiet);
    let learned = learning::learn(
        spec,
        robots,
        &lookup(store),
        actors,
        learning::workers(),
        |p| {
            bar.progress(&p);
            true
        },
    )?;
    bar.finish(&learned);
    Ok(learned)
}

/// Loads the schemas a schema uses from `store`.
fn lookup(store: &SchemaStore) -> impl Fn(&str) -> Result<Schema, MemoryError> + Sync + '_ {
    move |name: &str| store.load_used(name)
}

/// `cb learn`.
pub fn learn(args: LearnArgs) -> Result<()> {
    let mut spec = match (&args.spec, args.shipped) {
        (Some(path), _) => read_spec(path)?,
        (None, Some(shipped)) => shipped.spec(),
        (None, None) => bail!("name a shipped schema (searchtrack, reachgrab) or give --spec FILE"),
    };
    args.settings.apply(&mut spec)?;
    if let Some(on) = &args.on {
        if !args.robot_file.is_none() {
            bail!("--on learns with that node's robots: give --robot-file to `cb sim` there");
        }
        return crate::learner::learn_on(&args.net, on, &spec, args.direct);
    }
    let robots = args.robot_file.models()?;
    let store = SchemaStore::open(&args.store)?;
    let learned = learn_schema(&spec, &robots, &store, args.quiet, !args.direct)?;
    println!("{}", summary(&learned.to_optimal));
    let path = store.save(&learned.schema)?;
    println!("saved {}", path.display());
    write_figures(&learned, &args.out)
}

/// The learning curve (SVG) and the policy graph (DOT and SVG) of a learning run, in `out`.
fn write_figures(learned: &Learned, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let name = &learned.schema.name;
    let curve = out.join(format!("{name}-curve.svg"));
    plot_curves(name, &learned.curves, &curve)?;
    println!("learning curve: {}", curve.display());
    let dot = out.join(format!("{name}-policy.dot"));
    std::fs::write(&dot, policy_dot(&learned.schema))
        .with_context(|| format!("cannot write {}", dot.display()))?;
    let svg = out.join(format!("{name}-policy.svg"));
    let drawn = policy_svg(&learned.schema)
        .map_err(|e| anyhow::anyhow!("cannot lay out the policy graph: {e}"))?;
    std::fs::write(&svg, drawn).with_context(|| format!("cannot write {}", svg.display()))?;
    println!("policy graph: {} and {}", dot.display(), svg.display());
    Ok(())
}

/// The mean ± sd of the greedy evaluation return over the runs, per episode, as SVG.
pub fn plot_curves(name: &str, curves: &[Curve], path: &Path) -> Result<()> {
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
                format!(
                    "{name}: greedy return, mean ± sd over {} seeds",
                    curves.len()
                ),
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(1f64..n.max(2) as f64, lo..hi)?;
        chart
            .configure_mesh()
            .x_desc("learning episode")
            .x_label_formatter(&|x| format!("{x:.0}"))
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
    /// Print a schema's policy graph as DOT (or SVG).
    Graph {
        name: String,
        #[arg(long, default_value = DEFAULT_STORE)]
        store: PathBuf,
        #[arg(long)]
        svg: bool,
    },
    /// Rebind a schema's resources (`FROM=TO`, repeatable, applied in order; `dexter/*=ubot5/*`
    /// renames a node) and store it under a new name, type-checked against the target robot;
    /// the schemas it uses go along as `<new name>.<used>`.
    Transfer {
        name: String,
        /// The new schema's name.
        #[arg(long = "as")]
        new_name: String,
        /// The built-in robot whose resources it must fit (or --robot-file).
        #[arg(long, value_enum)]
        robot: Option<crate::live::Robot>,
        #[command(flatten)]
        robot_file: crate::live::RobotFile,
        #[arg(long = "map", value_name = "FROM=TO")]
        maps: Vec<String>,
        #[arg(long, default_value = DEFAULT_STORE)]
        store: PathBuf,
    },
    /// Run a stored schema's greedy policy on fresh episodes of the robot it is bound to,
    /// without learning.
    Run {
        name: String,
        #[arg(long, default_value_t = 20)]
        episodes: u64,
        /// Run each episode on the direct path (laws stepped on the simulation by function
        /// calls) rather than as an actor tree (the robot served on a node, each episode a
        /// supervisor tree, each law a supervisor that binds it by URI and is torn down when
        /// its action ends).
        #[arg(long)]
        direct: bool,
        /// The robot's description file, for a schema bound to a robot of your own (see
        /// `cb schema transfer --robot-file`).
        #[command(flatten)]
        robot_file: crate::live::RobotFile,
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
            let state: Vec<String> = s
                .state
                .iter()
                .map(|e| match e {
                    Element::Controller { controller } => syntax::print_controller(controller),
                    Element::Schema { name } => format!("the schema {name}"),
                })
                .collect();
            println!("state: the predicates of {}", state.join(", "));
            let goals: Vec<String> = s.goals.iter().map(ToString::to_string).collect();
            println!("goals: {}", goals.join(", "));
            for (i, a) in s.actions.iter().enumerate() {
                match a {
                    Action::Law { name, law, limit } => println!(
                        "action {i} {name}: {}{}",
                        syntax::print(law),
                        limit.map_or(String::new(), |l| format!(" (at most {l} s)"))
                    ),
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
        SchemaCommand::Graph { name, store, svg } => {
            let s = SchemaStore::open(store)?.load(&name)?;
            let text = if svg {
                policy_svg(&s)
                    .map_err(|e| anyhow::anyhow!("cannot lay out the policy graph: {e}"))?
            } else {
                policy_dot(&s)
            };
            print!("{text}");
            Ok(())
        }
        SchemaCommand::Transfer {
            name,
            new_name,
            robot,
            robot_file,
            maps,
            store,
        } => {
            let model = robot_file.model(robot)?;
            let store = SchemaStore::open(store)?;
            let s = store.load(&name)?;
            let map = cb_actors::maps::resource_map(&maps, &store.bindings_of_tree(&s)?)?;
            let resources = cb_sim::specs::robot_resources(&model, model.name())?;
            for t in store.transfer_tree(&name, &new_name, &map, &resources)? {
                println!(
                    "saved {} ({} -> {})",
                    store
                        .dir()
                        .join(format!("{}.schema.json", t.name))
                        .display(),
                    t.provenance.transferred_from.as_deref().unwrap_or("?"),
                    t.name
                );
            }
            Ok(())
        }
        SchemaCommand::Run {
            name,
            episodes,
            direct,
            robot_file,
            store,
        } => {
            let store = SchemaStore::open(store)?;
            let s = store.load(&name)?;
            let seeds: Vec<u64> = (0..episodes).map(|k| 2_000_000 + k).collect();
            let model = match robot_file.is_none() {
                true => learning::robot_of(&s, &[])?,
                false => robot_file.model(None)?,
            };
            let outcomes = learning::evaluate_on(&model, &s, &lookup(&store), &seeds, !direct)?;
            let split = cb_sim::tasks::reachable(&model, &s, &seeds)?
                .map(|reachable| format!(" ({})", learning::Split::of(&outcomes, &reachable)));
            println!(
                "{name}: reached its goal in {:.0}% of {episodes} episodes{}",
                learning::rate(&outcomes) * 100.0,
                split.unwrap_or_default()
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

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Training runs (seeds) for the statistics.
    #[arg(long, default_value_t = 20)]
    seeds: u64,
    /// The first training seed (seeds FIRST..FIRST+N).
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Where the schemas, the learning curves and the policy graphs go.
    #[arg(long, default_value = "target/cb-demo")]
    out: PathBuf,
    /// Learn as actor trees too (the trials always are): the same episodes, bit for bit, as the
    /// direct path's, about three times slower (ten minutes or more).
    #[arg(long)]
    actors: bool,
}

/// `cb demo` (`cb_sim::demo`): prints each step, draws learning progress, writes the learning
/// curves and policy graphs, and prints the summary.
pub fn demo(args: DemoArgs) -> Result<()> {
    let started = std::time::Instant::now();
    let store_dir = args.out.join("schemas");
    let store = SchemaStore::open(&store_dir)?;
    let config = DemoConfig {
        seeds: args.seeds,
        first_seed: args.first_seed,
        learn_as_actors: args.actors,
        ..DemoConfig::default()
    };
    println!(
        "learning {}; every stored and transferred schema run as actor trees (the robot served \
         on a node, each episode a supervisor tree whose law supervisors bind by URI, own their \
         controllers' actors and are torn down when their action ends)",
        if config.learn_as_actors {
            "as actor trees"
        } else {
            "on the direct path (laws stepped on the simulation by function calls: the same \
             episodes bit for bit, faster; --actors to learn as actor trees too)"
        }
    );
    let mut bar: Option<LearnBar> = None;
    let mut failed: Option<anyhow::Error> = None;
    let reports = cb_sim::demo::run(&store, config, |event| match event {
        Event::Step { number, title } => println!("{number}. {title}"),
        Event::Learning(spec) => bar = Some(LearnBar::start(spec, false)),
        Event::Progress(p) => {
            if let Some(bar) = &bar {
                bar.progress(&p);
            }
        }
        Event::Learned(learned) => {
            if let Some(bar) = bar.take() {
                bar.finish(learned);
            }
            println!("   {}", summary(&learned.to_optimal));
            if let Err(e) = write_figures(learned, &args.out) {
                failed.get_or_insert(e);
            }
        }
        Event::Trial(t) => println!(
            "   {} reaches its goal in {:.0}% of {} fresh episodes{}{}",
            t.name,
            t.rate * 100.0,
            t.episodes,
            if t.actors {
                " (actor trees)"
            } else {
                " (direct)"
            },
            t.split.map_or(String::new(), |s| format!(": {s}"))
        ),
        Event::Transferred { from, saved, robot } => {
            println!("   {from} -> {} on {robot}", saved.join(" + "))
        }
        Event::Refused { from, to, error } => {
            println!("   {from} -> {to}: refused by the type check: {error}")
        }
        Event::Fetched(f) => println!(
            "   the base drove {:.1} m in {:.1} s, its centre never nearer than {:.2} m to an \
             obstacle, and stopped {:.2} m from the ball; the hand then reached it ({:.1} mm)",
            f.path,
            f.seconds,
            f.clearance,
            f.apart,
            f.miss * 1000.0
        ),
    })?;
    if let Some(e) = failed {
        return Err(e);
    }
    println!("summary:");
    for r in &reports {
        println!("   {}", r.0);
    }
    println!(
        "done in {:.1} s: schemas in {}, plots in {}",
        started.elapsed().as_secs_f64(),
        store_dir.display(),
        args.out.display()
    );
    Ok(())
}
