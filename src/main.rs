//! `cb`, the command-line program of controlbasis.
//!
//! # Layout
//! - `robot`: `cb robot inspect`, a chain's joints, tip pose and Jacobian from a URDF.
//! - `plan`: `cb plan`, a harmonic-function plan on a 2D occupancy map or a 3D scene.
//! - `scene`: scene files (bodies of the collision world, and a planning grid) as JSON.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod plan;
mod robot;
mod scene;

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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Robot { command } => robot::run(command),
        Command::Plan(args) => plan::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
