//! Reach: simulated Dexter's right hand goes to the red ball's position as its stereo head
//! triangulates it, with joint-range centring subject-to the reach:
//! `joint_centring(right_arm.joints, right_arm) <| hooke(right_hand.position, stereo.red, right_arm)`.
//!
//! Run: `cargo run --release --example reach`

#[path = "support/mod.rs"]
mod support;

use anyhow::{Context, Result, ensure};
use cb_sim::Model;

pub const REACH: &str = "joint_centring(dexter/right_arm.joints, dexter/right_arm) \
                         <| hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)";

fn main() -> Result<()> {
    let live = support::start(Model::dexter())?;
    // The head looks at the table, where both cameras see the ball.
    live.host.with(|s| s.place("head", &[-0.35, 0.95]))?;
    live.host.step(1);
    let seen = live
        .read("stereo.red")
        .context("the stereo head does not see the ball")?;
    println!("stereo sees the red ball at {seen:.4?}");
    let status = support::block_on(live.run("reach", REACH, 30.0))?;
    let ball = live.body("red_ball")?;
    let hand = live
        .read("right_hand.position")
        .context("no hand position")?;
    let miss = support::distance(&hand, &ball);
    println!("the hand is {:.1} mm from the ball's centre", miss * 1e3);
    ensure!(
        status.state.first() == Some(cb_services::Predicate::Converged),
        "reach ended in state {}",
        status.state
    );
    ensure!(miss < 0.005, "the hand missed the ball by {miss} m");
    println!("ok: the right hand reached the ball");
    Ok(())
}
