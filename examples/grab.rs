//! Grab: with the right hand at the red ball, the three fingers close until each fingertip
//! presses with the reference force: `hooke(right_hand.contact, grip, right_hand)`, contact
//! magnitudes from parry contacts between the fingertips and the ball.
//!
//! Run: `cargo run --release --example grab`

#[path = "support/mod.rs"]
mod support;

use anyhow::{Context, Result, ensure};
use cb_services::{Signal, SignalType};
use cb_sim::Model;

const REACH: &str = "joint_centring(dexter/right_arm.joints, dexter/right_arm) \
                     <| hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)";
const GRIP: f64 = 1.0;

fn main() -> Result<()> {
    let mut live = support::start(Model::dexter())?;
    live.host.with(|s| s.place("head", &[-0.35, 0.95]))?;
    live.reference(
        "grip",
        Signal::new(SignalType::Contact { points: 3 }, [GRIP; 3])?,
    )?;
    support::block_on(async {
        live.run("reach", REACH, 30.0).await?;
        let status = live
            .run(
                "grab",
                "hooke(dexter/right_hand.contact, dexter/grip, dexter/right_hand)",
                30.0,
            )
            .await?;
        let forces = live
            .read("right_hand.contact")
            .context("no contact reading")?;
        println!("fingertip forces {forces:.3?} N (reference {GRIP} N each)");
        ensure!(
            status.state == cb_services::State(vec![cb_services::Predicate::Converged]),
            "grab ended in state {}",
            status.state
        );
        ensure!(
            forces.iter().all(|f| (f - GRIP).abs() < 0.05 * GRIP),
            "the fingers do not press with {GRIP} N: {forces:?}"
        );
        println!("ok: the hand holds the ball with {GRIP} N per finger");
        Ok(())
    })
}
