//! Control laws through services on the simulated robots, in one process and in lockstep: the
//! law runner reads the robot's sensor services, steps, commands its effector services, and the
//! test steps the simulation between cycles, so every run is deterministic.
//!
//! Hermetic: one node on a unix socket, multicast scouting off, every await under a timeout.

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use cb_actors::contract::LawPhase;
use cb_actors::law::phase_of;
use cb_actors::{Cycle, LawConfig, LawRunner, ReferenceService, syntax};
use cb_runtime::node::{Node, NodeConfig};
use cb_services::signal::HeadingFrame;
use cb_services::{Signal, SignalType, State};
use cb_sim::{Pace, RobotKind, Sim, SimConfig, SimHost};
use tokio::time::timeout;

const LIMIT: Duration = Duration::from_secs(60);

fn socket(tag: &str) -> String {
    let path = std::env::temp_dir().join(format!("cb-sim-{}-{tag}.sock", std::process::id()));
    let _ = std::fs::remove_file(&path);
    format!("unixsock-stream/{}", path.display())
}

fn block_on<F: Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a runtime")
        .block_on(f)
}

struct Rig {
    node: Arc<Node>,
    host: SimHost,
    _refs: Vec<cb_runtime::node::ServiceHandle>,
}

fn rig(kind: RobotKind, tag: &str) -> Result<Rig> {
    let node = Arc::new(Node::start(&NodeConfig::new(
        kind.name(),
        &[&socket(tag)],
        &[],
    ))?);
    let sim = Sim::new(kind, kind.default_world(), SimConfig::default())?;
    let host = SimHost::start(&node, sim, Pace::Lockstep)?;
    Ok(Rig {
        node,
        host,
        _refs: Vec::new(),
    })
}

impl Rig {
    fn reference(&mut self, name: &str, signal: Signal) -> Result<()> {
        let service = ReferenceService::new(signal.ty().clone(), Some(signal));
        self._refs
            .push(self.node.serve("reference", name, service)?);
        Ok(())
    }

    /// Cycles `text` until it quiesces (or `max` cycles), stepping the simulation `steps` per
    /// cycle; returns the last state.
    async fn run(&self, text: &str, max: usize, steps: u64) -> Result<State> {
        let law = syntax::parse(text)?;
        let mut runner = LawRunner::bind(Arc::clone(&self.node), law, LawConfig::default())
            .await
            .context("bind")?;
        let mut last = State(Vec::new());
        for _ in 0..max {
            if let Cycle::Stepped(step) = runner.cycle().await? {
                last = step.state.clone();
                if phase_of(&step.state) == LawPhase::Quiescent {
                    break;
                }
            }
            self.host.step(steps);
        }
        Ok(last)
    }
}

#[test]
fn track_centres_the_red_ball_in_the_left_camera() -> Result<()> {
    block_on(async {
        let mut rig = rig(RobotKind::Dexter, "track")?;
        rig.host.with(|s| s.place("head", &[-0.2, 0.8]))?;
        let centre = Signal::new(
            SignalType::Heading {
                frame: HeadingFrame::ImagePlane,
            },
            [0.0, 0.0],
        )?;
        rig.reference("centre", centre)?;
        let seen = rig
            .host
            .with(|s| s.reading("left_camera.red").cloned())
            .unwrap();
        assert!(seen.value.is_some(), "the ball starts in view");
        let state = timeout(
            LIMIT,
            rig.run(
                "hooke(dexter/left_camera.red, dexter/centre, dexter/head)",
                400,
                2,
            ),
        )
        .await??;
        assert_eq!(state.to_string(), "1");
        let uv = rig
            .host
            .with(|s| s.reading("left_camera.red").cloned())
            .unwrap();
        let uv = uv.value.unwrap();
        assert!(uv.values().iter().all(|v| v.abs() < 0.01), "{uv:?}");
        Ok(())
    })
}
