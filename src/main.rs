//! `cb`, the command-line program of controlbasis.
//!
//! # Layout
//! - `robot`: `cb robot inspect`, a chain's joints, tip pose and Jacobian from a URDF.
//! - `plan`: `cb plan`, a harmonic-function plan on a 2D occupancy map or a 3D scene.
//! - `scene`: scene files (bodies of the collision world, and a planning grid) as JSON.
//! - `live`: `cb sim`, `cb router`, `cb ls`, `cb run`, `cb stop` — robots and laws over Zenoh.
//! - `learn`: `cb learn`, `cb schema` — the developmental assembler and the schema store.
//! - `console`: `cb console`, the control-basis GUI in a browser, a client of the network.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod console;
mod learn;
mod learner;
mod live;
mod plan;
mod robot;
mod scene;
mod seq;

/// The Control Basis API: typed closed-loop controllers, prioritized composition, learned schemas.
#[derive(Debug, Parser)]
#[command(name = "cb", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Robot models.
    Robot {
        #[command(subcommand)]
        command: robot::RobotCommand,
    },
    /// Plan a collision-free path with a harmonic potential on an occupancy map.
    Plan(plan::PlanArgs),
    /// Serve a simulated robot (Dexter, uBot-5, or one of your own by its robot description
    /// file) over Zenoh until Ctrl-C.
    Sim(live::SimArgs),
    /// Run a Zenoh router until Ctrl-C: robots, laws, learners and clients on other machines
    /// join it with `--mode client --connect <endpoint>` (`zenohd` works as well).
    Router(live::RouterArgs),
    /// List the sensors, references, effectors, potentials, controllers and laws being served.
    Ls(live::LsArgs),
    /// Compose a control law and run it, printing phi, phidot and the predicates live.
    ///
    /// The law is text or JSON. In text a controller is `potential(feedback, effector)`, or
    /// `potential(feedback, reference, effector)` for Hooke's law; resources are named
    /// `<node>/<name>` as `cb ls` prints them; `a <| b` (or `a ◁ b`) runs `a` subject-to `b`.
    /// For example:
    ///
    ///   cb run 'joint_centring(dexter/right_arm.joints, dexter/right_arm) <| hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)'
    ///
    /// It runs until the law is quiescent (its superior controller converged), Ctrl-C, `cb stop`
    /// or `--limit`; its effectors then hold where they are.
    #[command(verbatim_doc_comment)]
    Run(live::RunArgs),
    /// Run control laws one after another: each until it is quiescent or its superior
    /// controller loses its stimulus, then the next (the paper's sequences). For example:
    ///
    ///   cb seq 'hooke(dexter/head.joints, run/look, dexter/head)' 'hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)' --ref look=-0.35,0.95
    #[command(verbatim_doc_comment)]
    Seq(seq::SeqArgs),
    /// Stop running laws (all, or those of one name); their effectors hold.
    Stop(live::StopArgs),
    /// Serve the browser console on a local port: the resources in type-filtered boxes,
    /// controllers added by priority, laws run and changed while their potentials are plotted.
    Console(console::ConsoleArgs),
    /// Learn a schema with the developmental assembler, store it, plot its learning curve.
    Learn(Box<learn::LearnArgs>),
    /// The main job: Dexter learns SEARCHTRACK and REACHGRAB, they are transferred to other robots and run, uBot-5 fetches a ball and learns FETCH.
    Demo(learn::DemoArgs),
    /// The schema store: list, show, graph, transfer, run, remove.
    Schema {
        #[command(subcommand)]
        command: learn::SchemaCommand,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Every command: RUST_LOG (default `warn`), CB_LOG_FORMAT=json and CB_TRACE_CHROME=<file>
    // (a trace Perfetto opens; see `cb_runtime::telemetry`). The guard flushes the trace on exit.
    let _telemetry =
        match cb_runtime::telemetry::init(&cb_runtime::telemetry::TelemetryConfig::from_env()) {
            Ok(guard) => guard,
            Err(err) => {
                eprintln!("error: {err}");
                return ExitCode::FAILURE;
            }
        };
    let result = match cli.command {
        Command::Robot { command } => robot::run(command),
        Command::Plan(args) => plan::run(args),
        Command::Sim(args) => live::sim(args),
        Command::Router(args) => live::router(args),
        Command::Ls(args) => live::ls(args),
        Command::Run(args) => live::run(args),
        Command::Seq(args) => seq::seq(args),
        Command::Stop(args) => live::stop(args),
        Command::Console(args) => console::console(args),
        Command::Learn(args) => learn::learn(*args),
        Command::Demo(args) => learn::demo(args),
        Command::Schema { command } => learn::schema(command),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {}", report(&err));
            ExitCode::FAILURE
        }
    }
}

/// An error and its causes, `: ` between them, leaving out a cause whose message is already
/// in what comes before it (many of our errors say their cause in their own message).
fn report(err: &anyhow::Error) -> String {
    let mut out = err.to_string();
    for cause in err.chain().skip(1) {
        let text = cause.to_string();
        if !out.contains(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
    }
    out
}

#[cfg(test)]
mod report_tests {
    use super::report;

    /// An error that says its cause in its own message, as many of ours do.
    #[derive(Debug)]
    struct Saying(std::io::Error);

    impl std::fmt::Display for Saying {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "bad learning parameters: {}", self.0)
        }
    }

    impl std::error::Error for Saying {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn a_cause_already_said_is_not_said_again() {
        let inner = std::io::Error::other("alpha must be in (0, 1], got 2");
        let err = anyhow::Error::new(Saying(inner)).context("spec `searchtrack`");
        assert_eq!(
            report(&err),
            "spec `searchtrack`: bad learning parameters: alpha must be in (0, 1], got 2"
        );
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let err = anyhow::Error::new(io).context("cannot read `x.toml`");
        assert_eq!(report(&err), "cannot read `x.toml`: no such file");
    }
}
