//! How a node joins a Zenoh network: [`Mode`] and [`NodeConfig`], turned into a Zenoh
//! configuration here and nowhere else.

use std::num::NonZeroUsize;
use std::path::PathBuf;
use std::time::Duration;

use super::NodeError;

/// How the node joins a Zenoh network.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Mode {
    /// An embedded peer: a single machine needs no router.
    #[default]
    Peer,
    /// A client of the routers in `connect`: it talks to no one directly, and reconnects to
    /// them when a router goes away and comes back.
    Client,
    /// A Zenoh router: it routes between the clients and peers that connect to it (and other
    /// routers it connects to), listening only where `listen` says.
    Router,
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Peer => "peer",
            Self::Client => "client",
            Self::Router => "router",
        })
    }
}

/// Everything needed to start a node.
#[derive(Clone, Debug)]
pub struct NodeConfig {
    pub name: String,
    pub mode: Mode,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447` or `unixsock-stream//tmp/cb.sock`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Multicast scouting finds peers on the LAN; off unless asked for.
    pub multicast_scouting: bool,
    /// A Zenoh JSON5 configuration file (TLS, access control, …) applied first; the fields above
    /// override it where set.
    pub zenoh_config: Option<PathBuf>,
    /// How long a call waits for a reply.
    pub timeout: Duration,
    /// Worker threads of the node's own multi-thread runtime (Zenoh and the node's tasks).
    pub threads: NonZeroUsize,
    /// Workers of the dispatcher queue that answers the node's services' requests.
    pub workers: NonZeroUsize,
    /// How long [`Node::start`](super::Node::start) waits for the Zenoh session to open.
    pub open_timeout: Duration,
}

impl NodeConfig {
    /// A peer named `name` that listens on `listen` and connects to `connect`, scouting off.
    pub fn new(name: &str, listen: &[&str], connect: &[&str]) -> Self {
        Self {
            name: name.to_string(),
            mode: Mode::Peer,
            listen: listen.iter().map(|s| s.to_string()).collect(),
            connect: connect.iter().map(|s| s.to_string()).collect(),
            multicast_scouting: false,
            zenoh_config: None,
            timeout: Duration::from_secs(5),
            threads: NonZeroUsize::new(2).expect("2 is not zero"),
            workers: NonZeroUsize::new(4).expect("4 is not zero"),
            open_timeout: Duration::from_secs(30),
        }
    }

    pub(super) fn zenoh(&self) -> Result<zenoh::Config, NodeError> {
        let bad = |e: zenoh::Error| NodeError::Config(e.to_string());
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| NodeError::Config(format!("{}: {e}", path.display())))?,
            None => zenoh::Config::default(),
        };
        let mode = match self.mode {
            Mode::Peer => "\"peer\"",
            Mode::Client => "\"client\"",
            Mode::Router => "\"router\"",
        };
        if self.mode == Mode::Client && !self.listen.is_empty() {
            return Err(NodeError::Config(
                "a client does not listen: it connects to routers (give --connect)".into(),
            ));
        }
        let endpoints = !self.connect.is_empty() || !self.listen.is_empty();
        if self.mode != Mode::Peer && !endpoints && self.zenoh_config.is_none() {
            return Err(NodeError::Config(format!(
                "a {} needs an endpoint: {}",
                self.mode,
                match self.mode {
                    Mode::Client => "the routers to connect to",
                    _ => "where to listen",
                }
            )));
        }
        config.insert_json5("mode", mode).map_err(bad)?;
        let list = |v: &[String]| serde_json::to_string(v).expect("strings serialize");
        // A router listens only where told (Zenoh's own default is every interface).
        let router_default = self.mode == Mode::Router && self.zenoh_config.is_none();
        if !self.listen.is_empty() || router_default {
            config
                .insert_json5("listen/endpoints", &list(&self.listen))
                .map_err(bad)?;
        }
        if !self.connect.is_empty() {
            config
                .insert_json5("connect/endpoints", &list(&self.connect))
                .map_err(bad)?;
        }
        config
            .insert_json5(
                "scouting/multicast/enabled",
                &self.multicast_scouting.to_string(),
            )
            .map_err(bad)?;
        Ok(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(mode: Mode, listen: &[&str], connect: &[&str]) -> NodeConfig {
        NodeConfig {
            mode,
            ..NodeConfig::new("n", listen, connect)
        }
    }

    #[test]
    fn clients_and_routers_are_checked_and_a_router_listens_only_where_told() {
        let link = "tcp/127.0.0.1:7447";
        let error = |c: NodeConfig| c.zenoh().unwrap_err().to_string();
        assert!(error(with(Mode::Client, &[link], &[link])).contains("a client does not listen"));
        assert!(error(with(Mode::Client, &[], &[])).contains("the routers to connect to"));
        assert!(error(with(Mode::Router, &[], &[])).contains("where to listen"));

        let router = with(Mode::Router, &[], &["tcp/127.0.0.1:7448"])
            .zenoh()
            .unwrap();
        assert_eq!(router.get_json("mode").unwrap(), "\"router\"");
        assert_eq!(router.get_json("listen/endpoints").unwrap(), "[]");
        let client = with(Mode::Client, &[], &[link]).zenoh().unwrap();
        assert_eq!(client.get_json("mode").unwrap(), "\"client\"");
    }
}
