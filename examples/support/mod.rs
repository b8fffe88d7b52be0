//! What the live examples share: a simulated robot served on an embedded node in this process
//! (ten times faster than real time), references, and a law run through its supervisor with its
//! status printed live.

#![allow(dead_code)] // each example uses part of this support module

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use cb_actors::contract::{LawPhase, LawStatus};
use cb_actors::{Law, LawConfig, serve_reference, syntax};
use cb_runtime::node::{Node, NodeConfig, ServiceHandle};
use cb_services::Signal;
use cb_services::math::Vector3;
use cb_sim::{Model, Pace, Sim, SimConfig, SimHost};

pub struct Live {
    pub node: Arc<Node>,
    pub host: SimHost,
    refs: Vec<ServiceHandle>,
}

/// `kind` in its own scene, served on an embedded node that listens on a unix socket of its own.
pub fn start(kind: Model) -> Result<Live> {
    let path = std::env::temp_dir().join(format!("cb-example-{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&path);
    let link = format!("unixsock-stream/{}", path.display());
    let node = Arc::new(Node::start(&NodeConfig::new(kind.name(), &[&link], &[]))?);
    let sim = Sim::new(&kind, kind.default_world(), SimConfig::default())?;
    let host = SimHost::start(&node, sim, Pace::FAST)?;
    Ok(Live {
        node,
        host,
        refs: Vec::new(),
    })
}

impl Live {
    /// Serves a reference `cb/<node>/reference/<name>`.
    pub fn reference(&mut self, name: &str, signal: Signal) -> Result<()> {
        self.refs.push(serve_reference(&self.node, name, signal)?);
        Ok(())
    }

    /// Runs the law `text` until it is quiescent or `limit` seconds (wall) pass, printing its
    /// status every tenth cycle; returns the last status.
    pub async fn run(&self, name: &str, text: &str, limit: f64) -> Result<LawStatus> {
        let law = syntax::parse(text)?;
        println!("law {name}: {text}");
        let mut law = Law::start(Arc::clone(&self.node), name, law, LawConfig::default())
            .await
            .with_context(|| format!("cannot bind {name}"))?;
        let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(limit);
        let mut last = law.status();
        while let Ok(Some(status)) = tokio::time::timeout_at(deadline, law.next_status()).await {
            if status.cycle % 10 == 0 || status.phase == LawPhase::Quiescent {
                println!("  {status}");
            }
            let done = status.phase == LawPhase::Quiescent;
            last = status;
            if done {
                break;
            }
        }
        law.stop().await;
        println!("law {name}: {:?}, state {}", last.phase, last.state);
        Ok(last)
    }

    /// A sensor's current value, read from the simulation.
    pub fn read(&self, sensor: &str) -> Option<Vec<f64>> {
        self.host
            .with(|s| s.reading(sensor).and_then(|r| r.value.clone()))
            .map(|v| v.values().to_vec())
    }

    /// Where a body of the world is (the ground truth the examples check against).
    pub fn body(&self, name: &str) -> Result<Vector3<f64>> {
        self.host.with(|s| {
            s.world()
                .get(name)
                .map(|b| b.pose().translation.vector)
                .with_context(|| format!("no body `{name}`"))
        })
    }
}

/// A current-thread runtime, as an actix arbiter is; the node runs Zenoh on its own.
pub fn block_on<F: Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a runtime")
        .block_on(f)
}

/// Distance between a position sensor's reading and a point.
pub fn distance(reading: &[f64], to: &Vector3<f64>) -> f64 {
    (Vector3::new(reading[0], reading[1], reading[2]) - to).norm()
}
