//! Track: the paper's `c(phi_h, e_gamma, theta_head)` — Hooke's law on the left camera's image
//! heading of the red ball against the image centre, through the head's pan and tilt — centres
//! the ball in the left camera of simulated Dexter.
//!
//! Run: `cargo run --release --example track`

#[path = "support/mod.rs"]
mod support;

use anyhow::{Result, ensure};
use cb_services::signal::HeadingFrame;
use cb_services::{Signal, SignalType};
use cb_sim::Model;

fn main() -> Result<()> {
    let mut live = support::start(Model::dexter())?;
    // The head starts turned away: the ball sits near the corner of the left image.
    live.host.with(|s| s.place("head", &[-0.2, 0.8]))?;
    live.host.step(1);
    let start = live.read("left_camera.red");
    println!("the red ball in the left image at {start:?}");
    let centre = Signal::new(
        SignalType::Heading {
            frame: HeadingFrame::ImagePlane,
        },
        [0.0, 0.0],
    )?;
    live.reference("centre", centre)?;
    let status = support::block_on(live.run(
        "track",
        "hooke(dexter/left_camera.red, dexter/centre, dexter/head)",
        20.0,
    ))?;
    let uv = live.read("left_camera.red");
    println!("the red ball in the left image at {uv:?}");
    ensure!(
        status.state == cb_services::State(vec![cb_services::Predicate::Converged]),
        "track ended in state {}",
        status.state
    );
    let uv = uv.ok_or_else(|| anyhow::anyhow!("the ball left the image"))?;
    ensure!(
        uv.iter().all(|v| v.abs() < 0.01),
        "the ball is not centred: {uv:?}"
    );
    println!("ok: the ball is centred in the left camera");
    Ok(())
}
