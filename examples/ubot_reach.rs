//! The reach law bound to uBot-5: the same `joint_centring <| hooke(hand position, target, arm)`
//! composition as Dexter's, written for uBot-5's right arm (4 DOF, on a mobile base), reaching
//! the red ball on its low table. The target is a reference set to the ball's position (its RGB-D
//! camera's `ubot5/depth.red` serves the same once the ball is in view).
//!
//! Run: `cargo run --release --example ubot_reach`

#[path = "support/mod.rs"]
mod support;

use anyhow::{Context, Result, ensure};
use cb_services::Signal;
use cb_sim::Model;

const REACH: &str = "joint_centring(ubot5/right_arm.joints, ubot5/right_arm) \
                     <| hooke(ubot5/right_hand.position, ubot5/target, ubot5/right_arm)";

fn main() -> Result<()> {
    let mut live = support::start(Model::ubot5())?;
    let ball = live.body("red_ball")?;
    live.reference("target", Signal::position(&ball)?)?;
    let status = support::block_on(live.run("reach", REACH, 30.0))?;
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
    println!("ok: uBot-5's right hand reached the ball");
    Ok(())
}
