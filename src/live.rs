//! The live commands, over Zenoh: `cb sim` serves a simulated robot, `cb ls` lists what is
//! discovered, `cb run` composes and runs a control law, `cb stop` stops running laws.
//!
//! Processes find each other by explicit endpoints (multicast scouting stays off): `cb sim`
//! listens on `tcp/127.0.0.1:7447` unless told otherwise, and the other commands connect there.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use cb_actors::contract::{Address, LawPhase, LawStatus, SensorState, ServiceKind};
use cb_actors::{Law, LawConfig, syntax};
use cb_runtime::node::{Filter, Mode, Node, NodeConfig};
use cb_runtime::wire::{Operation, ServiceInfo, Uri};
use cb_services::{ControlLaw, PotentialKind, Resource, ResourceSet};
use cb_sim::{Model, Pace, Sim, SimConfig, SimHost};
use clap::{Args, ValueEnum};

/// The endpoint `cb sim` listens on and the other commands connect to by default.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// The endpoints a command listens on and connects to, and a Zenoh configuration file.
#[derive(Debug, Args)]
pub(crate) struct Endpoints {
    /// Endpoints to listen on (repeatable), e.g. `tcp/127.0.0.1:7447` or `unixsock-stream//tmp/cb.sock`.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Endpoints to connect to (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// A Zenoh JSON5 configuration file (TLS, access control), applied first.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
}

/// Where a command joins the Zenoh network.
#[derive(Debug, Args)]
pub(crate) struct Net {
    #[command(flatten)]
    endpoints: Endpoints,
    /// How to join: as a peer (talking to the others directly), or as a client of the routers
    /// given by --connect (see `cb router`).
    #[arg(long, value_enum, default_value_t = NetMode::Peer)]
    mode: NetMode,
    /// Seconds to wait for an answer.
    #[arg(long, default_value_t = 2.0)]
    timeout: f64,
}

/// How a command joins the network (`--mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub(crate) enum NetMode {
    Peer,
    Client,
}

impl Net {
    /// A node named `name`; listens on `default_listen` and connects to `default_connect` when
    /// no endpoint is given.
    fn node(&self, name: &str, default_listen: &[&str], default_connect: &[&str]) -> Result<Node> {
        let Endpoints {
            listen,
            connect,
            zenoh_config,
        } = &self.endpoints;
        let client = self.mode == NetMode::Client;
        let (listen, connect) = if listen.is_empty() && connect.is_empty() {
            // A client listens nowhere, whatever the command's default.
            let listen = if client { &[][..] } else { default_listen };
            (
                listen.iter().map(|s| s.to_string()).collect(),
                default_connect.iter().map(|s| s.to_string()).collect(),
            )
        } else {
            (listen.clone(), connect.clone())
        };
        anyhow::ensure!(
            self.timeout > 0.0 && self.timeout.is_finite(),
            "--timeout must be a number of seconds above zero"
        );
        // A client that is told to listen, or given no router, is refused by `NodeConfig`.
        let mut config = NodeConfig::new(name, &[], &[]);
        config.mode = if client { Mode::Client } else { Mode::Peer };
        config.listen = listen;
        config.connect = connect;
        config.zenoh_config = zenoh_config.clone();
        config.timeout = Duration::from_secs_f64(self.timeout);
        Node::start(&config).with_context(|| format!("cannot start node `{name}`"))
    }

    pub(crate) fn client(&self, name: &str) -> Result<Node> {
        self.node(name, &[], &[DEFAULT_ENDPOINT])
    }
}

/// The built-in simulated robots.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Robot {
    Dexter,
    Ubot5,
}

impl Robot {
    pub(crate) fn model(self) -> Model {
        match self {
            Self::Dexter => Model::dexter(),
            Self::Ubot5 => Model::ubot5(),
        }
    }
}

/// A robot given by its description file (docs/ROBOT_DESCRIPTION.md).
#[derive(Debug, Args)]
pub(crate) struct RobotFile {
    /// A robot description file (TOML beside a URDF) for a robot of your own, instead of a
    /// built-in one.
    #[arg(long = "robot-file", value_name = "FILE")]
    file: Option<PathBuf>,
    /// The URDF, when the description names none or another one.
    #[arg(long, value_name = "FILE", requires = "file")]
    urdf: Option<PathBuf>,
}

impl RobotFile {
    /// Whether no file is given.
    pub(crate) fn is_none(&self) -> bool {
        self.file.is_none()
    }

    /// The robot the file describes, if one is given.
    pub(crate) fn models(&self) -> Result<Vec<Model>> {
        match &self.file {
            Some(_) => Ok(vec![self.model(None)?]),
            None => Ok(Vec::new()),
        }
    }

    /// The robot this file describes, or `builtin`; one of the two is given.
    pub(crate) fn model(&self, builtin: Option<Robot>) -> Result<Model> {
        match (&self.file, builtin) {
            (Some(file), None) => Model::load(file, self.urdf.as_deref())
                .with_context(|| format!("robot description `{}`", file.display())),
            (None, Some(robot)) => Ok(robot.model()),
            (None, None) => bail!(
                "give a robot: {} or --robot-file FILE",
                Model::BUILTIN.join(", ")
            ),
            (Some(_), Some(_)) => bail!("give a built-in robot or --robot-file FILE, not both"),
        }
    }
}

#[derive(Debug, Args)]
pub struct SimArgs {
    /// The robot: a built-in one, or --robot-file FILE for your own.
    robot: Option<Robot>,
    /// A robot description file (TOML beside a URDF; docs/ROBOT_DESCRIPTION.md) for a robot of
    /// your own, instead of a built-in one.
    #[arg(long = "robot-file", visible_alias = "robot", value_name = "FILE")]
    robot_file: Option<PathBuf>,
    /// The URDF, when the description names none or another one.
    #[arg(long, value_name = "FILE", requires = "robot_file")]
    urdf: Option<PathBuf>,
    /// Pace simulated time to the wall clock (default: ten times faster).
    #[arg(long)]
    realtime: bool,
    /// A JSON scene file (bodies: tables, obstacles, coloured objects) instead of the robot's own.
    #[arg(long, value_name = "FILE")]
    scene: Option<PathBuf>,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Seconds (simulated) without a command after which an effector holds.
    #[arg(long, default_value_t = 0.5)]
    watchdog: f64,
    /// The node's name (default: the robot's).
    #[arg(long)]
    name: Option<String>,
    /// Also serve this schema store (a directory) as `cb/<node>/memory/schemas`, and a learner
    /// that learns schema specs into it (`cb/<node>/manager/learning`, `cb learn --on`).
    #[arg(long, value_name = "DIR")]
    store: Option<PathBuf>,
    #[command(flatten)]
    net: Net,
}

/// `cb sim`: serves a simulated robot until Ctrl-C.
pub fn sim(args: SimArgs) -> Result<()> {
    let kind = RobotFile {
        file: args.robot_file.clone(),
        urdf: args.urdf.clone(),
    }
    .model(args.robot)?;
    let world = match &args.scene {
        Some(path) => crate::scene::load(path)?.world,
        None => kind.default_world(),
    };
    let config = SimConfig {
        seed: args.seed,
        watchdog: args.watchdog,
        ..SimConfig::default()
    };
    let sim = Sim::new(&kind, world, config).context("cannot build the simulation")?;
    let name = args.name.as_deref().unwrap_or(kind.name());
    let node = args.net.node(name, &[DEFAULT_ENDPOINT], &[])?;
    let pace = if args.realtime {
        Pace::RealTime
    } else {
        Pace::FAST
    };
    let node = Arc::new(node);
    let host = SimHost::start(&node, sim, pace).context("cannot serve the simulation")?;
    let manager = cb_actors::LawManager::serve(&node, LawConfig::default())
        .context("cannot serve the law manager")?;
    let resources = host.with(|s| cb_actors::Robot::resources(&*s));
    println!(
        "serving {} as node `{name}` ({}); Ctrl-C to stop",
        kind.name(),
        if args.realtime {
            "real time"
        } else {
            "10x real time"
        }
    );
    for r in resources.resources() {
        println!(
            "  {:<32} {:<9} {}",
            format!("{name}/{}", r.name),
            r.role.to_string(),
            r.ty
        );
    }
    println!("  cb/{name}/manager/laws (the law manager: start and stop laws on this node)");
    let store = match &args.store {
        Some(dir) => {
            let store = cb_actors::memory::SchemaStore::open(dir)?;
            let handle = cb_actors::memory_service::serve_store(&node, store)
                .context("cannot serve the schema store")?;
            let learner = cb_sim::learner::serve_learner(&node, dir.clone(), vec![kind.clone()])
                .context("cannot serve the learner")?;
            println!(
                "  cb/{name}/memory/schemas (the schema store in {})",
                dir.display()
            );
            println!(
                "  cb/{name}/manager/learning (the learner: learn schema specs on this node, into the store)"
            );
            Some((handle, learner))
        }
        None => None,
    };
    wait_for_ctrl_c()?;
    drop(store);
    drop(manager);
    drop(host);
    Ok(())
}

#[derive(Debug, Args)]
pub struct RouterArgs {
    /// Where it listens (default tcp/127.0.0.1:7447) and the other routers it connects to.
    #[command(flatten)]
    endpoints: Endpoints,
    /// The router's node name.
    #[arg(long, default_value = "router")]
    name: String,
}

/// `cb router`: a Zenoh router (the zenoh crate's, in this binary) until Ctrl-C.
pub fn router(args: RouterArgs) -> Result<()> {
    let Endpoints {
        listen,
        connect,
        zenoh_config,
    } = args.endpoints;
    let listen = if listen.is_empty() && zenoh_config.is_none() {
        vec![DEFAULT_ENDPOINT.to_string()]
    } else {
        listen
    };
    let mut config = NodeConfig::new(&args.name, &[], &[]);
    config.mode = Mode::Router;
    config.listen = listen.clone();
    config.connect = connect.clone();
    config.zenoh_config = zenoh_config;
    let node =
        Node::start(&config).with_context(|| format!("cannot start router `{}`", args.name))?;
    // One write: a reader of the first line only (a test waiting for it) may close the pipe.
    println!(
        "router `{}` listening on {}{}; Ctrl-C to stop\n  robots, laws and clients join it \
         with `--mode client --connect <endpoint>`",
        args.name,
        if listen.is_empty() {
            "what its Zenoh configuration says".to_string()
        } else {
            listen.join(", ")
        },
        if connect.is_empty() {
            String::new()
        } else {
            format!(", connected to {}", connect.join(", "))
        }
    );
    wait_for_ctrl_c()?;
    drop(node);
    Ok(())
}

pub(crate) fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("cannot start a runtime")
}

fn wait_for_ctrl_c() -> Result<()> {
    runtime()?
        .block_on(tokio::signal::ctrl_c())
        .context("cannot wait for Ctrl-C")
}

#[derive(Debug, Args)]
pub struct LsArgs {
    /// Only services of this kind: sensor, reference, effector, potential, controller, law,
    /// manager or memory.
    #[arg(long, value_parser = clap::value_parser!(ServiceKind))]
    kind: Option<ServiceKind>,
    /// Only resources of this signal type: its name (`position`, `heading`, `configuration`, …)
    /// or its full form (`configuration(dexter.right_arm, 7)`).
    #[arg(long = "type", value_name = "TYPE")]
    ty: Option<String>,
    /// Only the resources a controller on this potential can take as its feedback or reference.
    #[arg(long, value_name = "POTENTIAL")]
    fits: Option<String>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    net: Net,
}

/// `cb ls`: what the network serves, filtered like the paper's type boxes.
pub fn ls(args: LsArgs) -> Result<()> {
    let fits = args
        .fits
        .as_deref()
        .map(|p| {
            PotentialKind::ALL
                .into_iter()
                .find(|k| k.name() == p)
                .with_context(|| {
                    format!(
                        "`{p}` is not a potential; the potentials are {}",
                        PotentialKind::ALL.map(|k| k.name()).join(", ")
                    )
                })
        })
        .transpose()?;
    let node = args.net.client(&format!("cb-ls-{}", std::process::id()))?;
    let rt = runtime()?;
    let filter = Filter {
        kind: args.kind.map(|k| k.to_string()),
        ..Filter::default()
    };
    let mut infos = rt
        .block_on(discover(&node, &filter))
        .context("cannot list services")?;
    if let Some(ty) = &args.ty {
        infos.retain(|i| i.ty == *ty || i.ty.split('(').next() == Some(ty.as_str()));
    }
    if let Some(potential) = fits {
        let keep = rt.block_on(fitting(&node, &infos, potential))?;
        infos.retain(|i| keep.contains(&i.uri.to_string()));
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&infos)?);
        return Ok(());
    }
    if infos.is_empty() {
        eprintln!("nothing found (is `cb sim` running, and are --connect/--listen right?)");
    }
    for i in &infos {
        println!(
            "{:<36} {:<10} {}",
            Address::of(&i.uri).map_or_else(|_| i.uri.to_string(), |a| a.to_string()),
            i.uri.kind,
            i.ty
        );
    }
    Ok(())
}

/// Lookups until two agree (a peer that just connected may not have answered yet).
async fn discover(node: &Node, filter: &Filter) -> Result<Vec<ServiceInfo>> {
    let mut last = node.lookup(filter).await?;
    for _ in 0..10 {
        tokio::time::sleep(Duration::from_millis(100)).await;
        let now = node.lookup(filter).await?;
        if now == last && !now.is_empty() {
            break;
        }
        last = now;
    }
    Ok(last)
}

/// The URIs of the resources in `infos` that fit `potential` (by their full types).
async fn fitting(
    node: &Node,
    infos: &[ServiceInfo],
    potential: PotentialKind,
) -> Result<Vec<String>> {
    let mut set = ResourceSet::new();
    let mut uris = Vec::new();
    for i in infos {
        let Some(role) = ServiceKind::of(&i.uri).and_then(ServiceKind::role) else {
            continue;
        };
        let value = node.call(&i.uri, Operation::Get).await?;
        let ty = match role {
            cb_services::Role::Effector => {
                serde_json::from_value::<cb_actors::contract::EffectorStatus>(value)?.ty
            }
            _ => serde_json::from_value::<SensorState>(value)?.ty,
        };
        let name = Address::of(&i.uri)?.name().clone();
        if set.add(Resource::new(name.clone(), role, ty)).is_ok() {
            uris.push((name, i.uri.to_string()));
        }
    }
    let references = set.resources().iter().filter(|r| {
        r.role == cb_services::Role::Reference
            && potential.takes_reference()
            && potential.accepts(&r.ty)
    });
    let fit: Vec<String> = set
        .fits(potential)
        .into_iter()
        .chain(references)
        .map(|r| r.name.to_string())
        .collect();
    Ok(uris
        .into_iter()
        .filter(|(n, _)| fit.contains(&n.to_string()))
        .map(|(_, u)| u)
        .collect())
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// The law: text (`a <| b`: a subject-to b; see `cb run --help`) or JSON (starting with `{`).
    law: String,
    /// The law's name (its URI is `cb/<node>/law/<name>`).
    #[arg(long, default_value = "law")]
    name: String,
    /// This process's node name: the law is served here (unless `--on`), and so are the `--ref`
    /// references.
    #[arg(long, default_value = "run")]
    node: String,
    /// Start the law on that node instead, through its law manager (`cb/<NODE>/manager/laws`):
    /// on the robot's own node (`--on dexter`) it reads the robot's frames in process. This
    /// process watches it, and stops it when it is done.
    #[arg(long, value_name = "NODE")]
    on: Option<String>,
    /// A reference this process serves, `NAME=v1,v2,...`, written `<node>/NAME` in the law
    /// (`run/NAME` by default). Its type is that of the feedback it is compared with.
    #[arg(long = "ref", value_name = "NAME=VALUES", allow_hyphen_values = true)]
    refs: Vec<String>,
    /// Keep running after quiescence, until Ctrl-C or `cb stop`.
    #[arg(long)]
    hold: bool,
    /// Give up after this many seconds (wall clock).
    #[arg(long, value_name = "SECONDS")]
    limit: Option<f64>,
    /// Print the law as JSON and exit without running it.
    #[arg(long)]
    print_json: bool,
    /// Print every n-th status (a law cycles once per frame of its robot: 1 kHz at `cb sim`'s
    /// default pace).
    #[arg(long, default_value_t = 100)]
    every: u64,
    #[command(flatten)]
    net: Net,
}

pub(crate) fn parse_law(text: &str) -> Result<ControlLaw> {
    if text.trim_start().starts_with('{') {
        serde_json::from_str(text).context("not a control law in JSON")
    } else {
        Ok(syntax::parse(text)?)
    }
}

/// `cb run`: binds the law, runs it and prints its status until quiescence, Ctrl-C, `cb stop`
/// or the time limit.
pub fn run(args: RunArgs) -> Result<()> {
    let law = parse_law(&args.law)?;
    if args.print_json {
        println!("{}", serde_json::to_string_pretty(&law)?);
        return Ok(());
    }
    if let Some(l) = args.limit {
        anyhow::ensure!(
            l > 0.0 && l.is_finite(),
            "--limit must be seconds above zero"
        );
    }
    let node = Arc::new(args.net.client(&args.node)?);
    let rt = runtime()?;
    rt.block_on(async {
        let _refs =
            serve_references(&node, &args.node, &args.refs, std::slice::from_ref(&law)).await?;
        let source = match &args.on {
            Some(on) => Statuses::Managed(Managed::start(&node, on, &args.name, &law).await?),
            None => Statuses::Local(bind(&node, &args.name, law).await?),
        };
        watch(source, &args).await
    })
}

/// Where `cb run` reads its law's statuses from.
enum Statuses {
    /// A law this process runs.
    Local(Law),
    /// A law another node's manager runs.
    Managed(Managed),
}

impl Statuses {
    async fn next(&mut self) -> Option<LawStatus> {
        match self {
            Self::Local(law) => law.next_status().await,
            Self::Managed(m) => m.next().await,
        }
    }

    async fn stop(self) {
        match self {
            Self::Local(law) => law.stop().await,
            Self::Managed(m) => m.stop().await,
        }
    }
}

/// A law started through a node's law manager, watched by its notifications.
struct Managed {
    node: Arc<Node>,
    manager: Uri,
    name: String,
    statuses: cb_runtime::node::Subscription,
}

impl Managed {
    async fn start(node: &Arc<Node>, on: &str, name: &str, law: &ControlLaw) -> Result<Self> {
        let manager = manager_of(on)?;
        let uri = Uri::new(on, ServiceKind::Law.as_str(), name)?;
        let statuses = node.subscribe(&uri).await?;
        let status = start_managed(node, on, name, law).await?;
        println!("running {} as {uri}", syntax::print(&status.law));
        Ok(Self {
            node: Arc::clone(node),
            manager,
            name: name.to_string(),
            statuses,
        })
    }

    async fn next(&mut self) -> Option<LawStatus> {
        loop {
            let note = self.statuses.next().await?;
            match serde_json::from_value(note.state) {
                Ok(status) => return Some(status),
                Err(e) => eprintln!("skipping a status that does not decode: {e}"),
            }
        }
    }

    async fn stop(self) {
        let stop = serde_json::json!({"stop": self.name});
        if let Err(e) = self
            .node
            .call(&self.manager, Operation::Update { patch: stop })
            .await
        {
            eprintln!("cannot stop the law through {}: {e}", self.manager);
        }
    }
}

/// The law manager of node `on` (`cb/<on>/manager/laws`).
pub(crate) fn manager_of(on: &str) -> Result<Uri> {
    Uri::new(on, ServiceKind::Manager.as_str(), "laws")
        .with_context(|| format!("`{on}` is not a node name"))
}

/// Starts `law` as `name` through the law manager of node `on` and waits (10 s at most) until it
/// is served, or the manager lists why it did not bind; its first status.
pub(crate) async fn start_managed(
    node: &Node,
    on: &str,
    name: &str,
    law: &ControlLaw,
) -> Result<LawStatus> {
    let manager = manager_of(on)?;
    let uri = Uri::new(on, ServiceKind::Law.as_str(), name)
        .with_context(|| format!("`{name}` is not a law name (a URI segment)"))?;
    let start = serde_json::json!({"start": {"name": name, "law": law}});
    node.call(&manager, Operation::Update { patch: start })
        .await
        .with_context(|| format!("cannot start the law through {manager}"))?;
    // The manager binds it in the background: it is served, or listed with its error.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        if let Ok(value) = node.call(&uri, Operation::Get).await {
            return serde_json::from_value(value).with_context(|| format!("{uri} is not a law"));
        }
        let listing = node.call(&manager, Operation::Get).await?;
        let listing: cb_actors::manager::ManagerState = serde_json::from_value(listing)
            .with_context(|| format!("{manager} is not a law manager"))?;
        if let Some(error) = listing.errors.get(name) {
            bail!("cannot bind the law on `{on}`: {error}");
        }
        if tokio::time::Instant::now() > deadline {
            bail!("the law did not start on `{on}` within 10 s");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Serves each `--ref NAME=VALUES` (as `<node_name>/NAME`) with the type of the feedback the
/// laws compare it with.
pub(crate) async fn serve_references(
    node: &Node,
    node_name: &str,
    refs: &[String],
    laws: &[ControlLaw],
) -> Result<Vec<cb_runtime::node::ServiceHandle>> {
    let mut handles = Vec::new();
    for r in refs {
        let (name, values) = r
            .split_once('=')
            .with_context(|| format!("--ref `{r}`: write NAME=v1,v2,..."))?;
        let values = values
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<Vec<_>, _>>()
            .with_context(|| format!("--ref `{r}`: the values must be numbers"))?;
        let full = format!("{node_name}/{name}");
        let feedback = laws
            .iter()
            .flat_map(|law| &law.controllers)
            .find(|e| {
                e.controller
                    .reference
                    .as_ref()
                    .is_some_and(|n| n.as_str() == full)
            })
            .map(|e| e.controller.feedback.clone())
            .with_context(|| format!("--ref `{name}`: no controller of the law uses `{full}`"))?;
        let address = Address::parse(&feedback)?;
        let mut state = None;
        for _ in 0..10 {
            for k in [ServiceKind::Sensor, ServiceKind::Reference] {
                if let Ok(v) = node.call(&address.uri(k), Operation::Get).await {
                    state = Some(v);
                    break;
                }
            }
            if state.is_some() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        let state =
            state.with_context(|| format!("--ref `{name}`: no sensor `{feedback}` answers"))?;
        let ty = serde_json::from_value::<SensorState>(state)
            .with_context(|| format!("`{feedback}` is not a sensor"))?
            .ty;
        let signal =
            cb_services::Signal::new(ty, values).with_context(|| format!("--ref `{name}`"))?;
        let service = cb_actors::ReferenceService::holding(signal);
        handles.push(
            node.serve_as_actor_async(ServiceKind::Reference.as_str(), name, service)
                .await?,
        );
    }
    Ok(handles)
}

pub(crate) async fn bind(node: &Arc<Node>, name: &str, law: ControlLaw) -> Result<Law> {
    let law = Law::start(Arc::clone(node), name, law, LawConfig::default())
        .await
        .context("cannot bind the law")?;
    println!(
        "running {} as {}",
        syntax::print(&law.status().law),
        law.uri()
    );
    Ok(law)
}

async fn watch(mut law: Statuses, args: &RunArgs) -> Result<()> {
    let limit = args.limit.map(Duration::from_secs_f64);
    let started = tokio::time::Instant::now();
    let mut last: Option<LawStatus> = None;
    let outcome = loop {
        let next = tokio::select! {
            s = law.next() => s,
            _ = tokio::signal::ctrl_c() => break "interrupted",
        };
        let Some(status) = next else { break "ended" };
        let every = args.every.max(1);
        // Every n-th status, and each change of phase (a lost law would otherwise print a line
        // per frame).
        if status.cycle % every == 0 || last.as_ref().is_none_or(|l| l.phase != status.phase) {
            print_status(&status, last.as_ref());
        }
        let phase = status.phase;
        last = Some(status);
        match phase {
            LawPhase::Quiescent if !args.hold => break "quiescent",
            LawPhase::Stopped => break "stopped",
            LawPhase::Failed => break "failed",
            _ => {}
        }
        if limit.is_some_and(|l| started.elapsed() > l) {
            break "time limit";
        }
    };
    law.stop().await;
    let state = last
        .as_ref()
        .map_or("?".to_string(), |s| s.state.to_string());
    println!("{outcome}: state {state}");
    match outcome {
        "quiescent" | "stopped" | "interrupted" => Ok(()),
        "failed" => bail!(
            "the law failed: {}",
            last.and_then(|s| s.error).unwrap_or_default()
        ),
        other => bail!("the law ended unconverged ({other})"),
    }
}

pub(crate) fn print_status(s: &LawStatus, previous: Option<&LawStatus>) {
    let mut line = s.to_string();
    if let Some(e) = &s.error
        && previous.and_then(|p| p.error.as_ref()) != Some(e)
    {
        line.push_str(&format!("  ! {e}"));
    }
    println!("{line}");
}

#[derive(Debug, Args)]
pub struct StopArgs {
    /// Only the laws of this name (default: every running law).
    name: Option<String>,
    #[command(flatten)]
    net: Net,
}

/// `cb stop`: drops running laws; their effectors hold.
pub fn stop(args: StopArgs) -> Result<()> {
    let node = args
        .net
        .client(&format!("cb-stop-{}", std::process::id()))?;
    let rt = runtime()?;
    rt.block_on(async {
        let filter = Filter {
            kind: Some(ServiceKind::Law.to_string()),
            name: args.name.clone(),
            ..Filter::default()
        };
        let laws = discover(&node, &filter).await?;
        if laws.is_empty() {
            bail!(
                "no running law{} found",
                args.name
                    .as_deref()
                    .map(|n| format!(" named `{n}`"))
                    .unwrap_or_default()
            );
        }
        for l in laws {
            node.call(&l.uri, Operation::Drop)
                .await
                .with_context(|| format!("cannot stop {}", l.uri))?;
            println!("stopped {}", l.uri);
        }
        Ok(())
    })
}
