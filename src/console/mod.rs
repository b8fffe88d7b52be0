//! `cb console`: the paper's control-basis GUI in a browser.
//!
//! The server is an ordinary client of the network: it finds resources, potentials, law
//! managers and laws with lookups, reads their types with `get`, starts, changes and stops laws
//! through the law managers and the laws' own URIs, and follows each law's status notifications,
//! all as `docs/PROTOCOL.md` describes. The page gets the directory and the statuses as
//! server-sent events (`/api/events`) and acts through a small JSON API; its assets are
//! compiled into this binary.
//!
//! # Layout
//! - `directory`: what the network serves, refreshed twice a second, with each resource's type
//!   and Jacobian mappings, and the statuses of the laws it finds.
//! - `api`: the HTTP routes: the type-filtered boxes, a law's check and text, starting, changing
//!   and stopping laws, the event stream, and the page's assets.
//! - `references`: set-points served through the law managers.
//! - `sequences`: laws run one after another, each until quiescent or lost (the sequence tab).
//! - `schemas`: the schema routes: the stores' schemas and their policy graphs, learning a
//!   schema spec on a node's learner.
//! - `world`: a body of a robot's world moved through its robot service.

use std::io::Write;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Args;

use crate::live::{Net, runtime};

mod api;
mod directory;
mod references;
mod schemas;
mod sequences;
mod world;

/// The port `cb console` serves on unless told otherwise.
pub const DEFAULT_PORT: u16 = 7880;

#[derive(Debug, Args)]
pub struct ConsoleArgs {
    /// The port to serve the page on (0: any free port; the address is printed).
    #[arg(long, default_value_t = DEFAULT_PORT)]
    port: u16,
    /// The address to serve on. The console can start and stop laws that move robots: serve it
    /// beyond this machine only on a network you trust.
    #[arg(long, default_value_t = IpAddr::V4(Ipv4Addr::LOCALHOST))]
    bind: IpAddr,
    /// This process's node name on the Zenoh network.
    #[arg(long, default_value = "console")]
    node: String,
    #[command(flatten)]
    net: Net,
}

/// `cb console`: serves the page until Ctrl-C.
pub fn console(args: ConsoleArgs) -> Result<()> {
    let node = Arc::new(args.net.client(&args.node)?);
    let rt = runtime()?;
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind(SocketAddr::new(args.bind, args.port))
            .await
            .with_context(|| format!("cannot serve on {}:{}", args.bind, args.port))?;
        let address = listener.local_addr()?;
        let directory = directory::Directory::start(Arc::clone(&node));
        let app = api::routes(api::Console {
            node: Arc::clone(&node),
            directory,
            sequences: Arc::default(),
        });
        // One line, flushed: a test (or a script) waits for it to learn the port.
        let mut out = std::io::stdout().lock();
        writeln!(
            out,
            "console at http://{address}/ (node `{}`); Ctrl-C to stop",
            args.node
        )?;
        out.flush()?;
        drop(out);
        axum::serve(listener, app)
            .with_graceful_shutdown(async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await
            .context("the console's server stopped")
    })
}
