//! A sequence on simulated Dexter: search (a saccade of the head to where the red cue was seen
//! before), track (centre the ball in the left camera), reach (the hand to the triangulated
//! ball, joint centring subject-to it), grab (the fingers to a reference force). Each law runs
//! until it quiesces or loses its stimulus, then the next one starts.
//!
//! Run: `cargo run --release --example reach_grab_sequence`

#[path = "support/mod.rs"]
mod support;

use anyhow::{Context, Result, ensure};
use cb_actors::LawConfig;
use cb_actors::contract::LawPhase;
use cb_actors::{sequence, syntax};
use cb_services::signal::HeadingFrame;
use cb_services::{Signal, SignalType};
use cb_sim::Model;

const STEPS: [(&str, &str); 4] = [
    (
        "search",
        "hooke(dexter/head.joints, dexter/glance, dexter/head)",
    ),
    (
        "track",
        "hooke(dexter/left_camera.red, dexter/centre, dexter/head)",
    ),
    (
        "reach",
        "joint_centring(dexter/right_arm.joints, dexter/right_arm) \
         <| hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)",
    ),
    (
        "grab",
        "hooke(dexter/right_hand.contact, dexter/grip, dexter/right_hand)",
    ),
];

fn main() -> Result<()> {
    let mut live = support::start(Model::dexter())?;
    let head = SignalType::configuration("pan_tilt", 2);
    live.reference("glance", Signal::new(head, [-0.35, 0.95])?)?;
    let image = SignalType::Heading {
        frame: HeadingFrame::ImagePlane,
    };
    live.reference("centre", Signal::new(image, [0.0, 0.0])?)?;
    live.reference(
        "grip",
        Signal::new(SignalType::Contact { points: 3 }, [1.0; 3])?,
    )?;
    ensure!(
        live.read("left_camera.red").is_none(),
        "the ball starts out of view"
    );
    let laws = STEPS
        .iter()
        .map(|(_, text)| syntax::parse(text))
        .collect::<Result<Vec<_>, _>>()?;
    let outcomes = support::block_on(sequence::run(&live.node, &laws, 10.0, LawConfig::default()))?;
    for ((name, _), o) in STEPS.iter().zip(&outcomes) {
        println!(
            "{name:<7} {:?} in {} cycles ({:.2} s simulated), state {}",
            o.phase, o.cycles, o.duration, o.state
        );
    }
    ensure!(outcomes.len() == STEPS.len(), "the sequence stopped early");
    for ((name, _), o) in STEPS.iter().zip(&outcomes) {
        ensure!(
            o.phase == LawPhase::Quiescent,
            "{name} did not quiesce: {o:?}"
        );
    }
    let ball = live.body("red_ball")?;
    let hand = live
        .read("right_hand.position")
        .context("no hand position")?;
    let forces = live
        .read("right_hand.contact")
        .context("no contact reading")?;
    println!(
        "the hand is {:.1} mm from the ball, fingertip forces {forces:.3?} N",
        support::distance(&hand, &ball) * 1e3
    );
    ensure!(
        support::distance(&hand, &ball) < 0.005,
        "the hand is not at the ball"
    );
    ensure!(
        forces.iter().all(|f| (f - 1.0).abs() < 0.05),
        "not grasped: {forces:?}"
    );
    println!("ok: searched, tracked, reached and grabbed");
    Ok(())
}
