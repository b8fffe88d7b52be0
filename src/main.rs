//! `cb`, the command-line program of controlbasis.
//!
//! # Layout
//! - `robot`: `cb robot inspect`, a chain's joints, tip pose and Jacobian from a URDF.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod robot;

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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Robot { command } => robot::run(command),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
