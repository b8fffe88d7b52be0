//! What the benches that run Dexter in a child process share.

use std::time::Duration;

use cb_actors::contract::ServiceKind;
use cb_runtime::node::{Filter, Node, NodeConfig};
use cb_sim::{Model, Pace, Sim, SimConfig, SimHost};

/// The child that is the robot: Dexter served at real time as node `remote`, listening on
/// `link`; prints `ready` once served, then serves until it is killed.
pub fn serve_dexter(link: &str) {
    let node = Node::start(&NodeConfig::new("remote", &[link], &[])).expect("the robot's node");
    let sim = Sim::new(
        &Model::dexter(),
        Model::dexter().default_world(),
        SimConfig::default(),
    )
    .expect("dexter builds");
    let _host = SimHost::start(&node, sim, Pace::Fast { factor: 1.0 }).expect("served");
    println!("ready");
    std::thread::sleep(Duration::from_secs(24 * 3600));
}

/// Waits until `node` finds a robot (the caller bounds the wait).
pub async fn robot_found(node: &Node) {
    let robots = Filter {
        kind: Some(ServiceKind::Robot.to_string()),
        ..Filter::default()
    };
    while node.lookup(&robots).await.unwrap().is_empty() {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
