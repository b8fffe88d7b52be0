//! Process-wide tracing set-up: `RUST_LOG` filtering, text or JSON logs, and an optional
//! Chrome/Perfetto trace file.
//!
//! Environment: `RUST_LOG` (default `warn`), `CB_LOG_FORMAT=json` for JSON lines, and
//! `CB_TRACE_CHROME=<file>` to write a trace that `chrome://tracing` or Perfetto opens. Spans
//! `cb.call` (client) and `cb.request` (service) carry `uri`, `op` and `trace_id`; the trace id
//! travels in the request's Zenoh attachment, so one request has one id in every process. A
//! frame's `cb.frame` span begins a trace that its put's attachment carries too, and a command's
//! `cb.command` span (where the command is taken) continues the trace it was sent in: the actors
//! layer's `cb.cycle`, `cb.evaluate` and `cb.compose` make one control cycle one trace.

use std::path::PathBuf;

use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer};

/// How to trace this process.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TelemetryConfig {
    /// JSON lines instead of text on standard error.
    pub json: bool,
    /// Write a Chrome/Perfetto trace to this file.
    pub chrome_trace: Option<PathBuf>,
}

impl TelemetryConfig {
    /// From `CB_LOG_FORMAT` and `CB_TRACE_CHROME`.
    pub fn from_env() -> Self {
        Self {
            json: std::env::var("CB_LOG_FORMAT").is_ok_and(|v| v.eq_ignore_ascii_case("json")),
            chrome_trace: std::env::var_os("CB_TRACE_CHROME").map(PathBuf::from),
        }
    }
}

/// Keeps the trace file open; dropping it flushes the file.
pub struct TelemetryGuard {
    _chrome: Option<tracing_chrome::FlushGuard>,
}

impl std::fmt::Debug for TelemetryGuard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TelemetryGuard").finish()
    }
}

/// Why tracing could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TelemetryError {
    #[error("a tracing subscriber is already installed in this process")]
    AlreadySet,
    #[error("cannot write the trace file `{path}`: {reason}")]
    TraceFile { path: PathBuf, reason: String },
}

/// Installs the process's tracing subscriber.
pub fn init(config: &TelemetryConfig) -> Result<TelemetryGuard, TelemetryError> {
    let filter = || EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn"));
    let logs = if config.json {
        tracing_subscriber::fmt::layer()
            .json()
            .with_writer(std::io::stderr)
            .with_filter(filter())
            .boxed()
    } else {
        tracing_subscriber::fmt::layer()
            .with_writer(std::io::stderr)
            .with_filter(filter())
            .boxed()
    };
    let (chrome, guard) = match &config.chrome_trace {
        Some(path) => {
            std::fs::File::create(path).map_err(|e| TelemetryError::TraceFile {
                path: path.clone(),
                reason: e.to_string(),
            })?;
            let (layer, guard) = tracing_chrome::ChromeLayerBuilder::new()
                .file(path)
                .include_args(true)
                .build();
            // The trace records cb spans whatever RUST_LOG says about logs.
            let only_cb = tracing_subscriber::filter::filter_fn(|m| m.name().starts_with("cb."));
            (Some(layer.with_filter(only_cb)), Some(guard))
        }
        None => (None, None),
    };
    tracing_subscriber::registry()
        .with(logs)
        .with(chrome)
        .try_init()
        .map_err(|_| TelemetryError::AlreadySet)?;
    Ok(TelemetryGuard { _chrome: guard })
}
