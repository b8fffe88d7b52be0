//! Test support shared by the workspace's integration tests, benchmarks and examples: what each
//! of them used to write for itself. Dev-only: no library of the project depends on it, and it
//! depends on nothing of the project, so every crate's tests can use it.
//!
//! # Layout
//! - [`block_on`]: a current-thread runtime, as actix's arbiters are (the node runs Zenoh on a
//!   runtime of its own, so this is how a test proves its calls work from one).
//! - [`bounded`]: [`block_on`] under a time limit, so a hang fails the test instead of stalling it.
//! - [`socket`]: a unix-socket endpoint of this process's own, so tests never meet another's
//!   nodes (hermetic, and no network beyond the machine); [`free_port`]: a loopback TCP port,
//!   for transports that need one (TLS).
//! - [`ChildGuard`]: a child process killed when the guard drops, however the test ends.
//! - [`rss_kib`]: a process's resident memory, for the benchmarks that show it stays flat.

use std::future::Future;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command};
use std::time::Duration;

/// Runs `f` to completion on a fresh current-thread runtime.
pub fn block_on<F: Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a current-thread runtime")
        .block_on(f)
}

/// [`block_on`] with a limit: panics naming `what` if `f` is not done within `limit`.
pub fn bounded<F: Future>(limit: Duration, what: &str, f: F) -> F::Output {
    block_on(async { tokio::time::timeout(limit, f).await })
        .unwrap_or_else(|_| panic!("{what} did not finish within {limit:?}"))
}

/// The resident memory of process `pid` in KiB (from `/proc`; 0 when it cannot be read).
pub fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

/// A Zenoh endpoint on a unix socket named after this process and `tag` (a stale file of the
/// same name is removed first).
pub fn socket(tag: &str) -> String {
    let path = std::env::temp_dir().join(format!("cb-test-{}-{tag}.sock", std::process::id()));
    let _ = std::fs::remove_file(&path);
    format!("unixsock-stream/{}", path.display())
}

/// A TCP port on 127.0.0.1 that was free a moment ago (bound and let go), for endpoints that
/// cannot be unix sockets, such as TLS.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free loopback port")
        .port()
}

/// A child process, killed (and reaped) when dropped.
#[derive(Debug)]
pub struct ChildGuard(pub Child);

impl ChildGuard {
    /// Spawns `command` under a guard.
    pub fn spawn(command: &mut Command) -> std::io::Result<Self> {
        command.spawn().map(Self)
    }

    /// The first line the child prints on its piped stdout (its `ready` line), read on a thread
    /// of its own; panics naming the child if none comes within `limit`.
    pub fn first_line(&mut self, limit: Duration) -> String {
        let stdout = self.0.stdout.take().expect("the child's stdout is piped");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = BufReader::new(stdout).read_line(&mut line);
            let _ = tx.send(line);
        });
        rx.recv_timeout(limit)
            .unwrap_or_else(|_| panic!("child {} printed no line within {limit:?}", self.0.id()))
    }

    /// Asks the child to end as Ctrl-C does (SIGINT, by its pid) and waits up to `limit` for it;
    /// returns whether it ended by itself (it is killed otherwise). For children that must flush
    /// something on the way out, such as a trace file.
    pub fn interrupt(&mut self, limit: Duration) -> bool {
        let pid = self.0.id().to_string();
        let sent = Command::new("kill")
            .args(["-INT", &pid])
            .status()
            .is_ok_and(|s| s.success());
        let start = std::time::Instant::now();
        while sent && start.elapsed() < limit {
            if let Ok(Some(_)) = self.0.try_wait() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.kill();
        false
    }

    /// Kills the child now (the test of a crash); the guard then has nothing left to do.
    pub fn kill(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        self.kill();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sockets_are_per_process_and_tag() {
        let a = socket("a");
        assert!(a.starts_with("unixsock-stream/"));
        assert!(a.contains(&std::process::id().to_string()));
        assert_ne!(a, socket("b"));
    }

    #[test]
    fn bounded_returns_what_finishes_and_fails_what_hangs() {
        assert_eq!(
            bounded(Duration::from_secs(5), "a ready future", async { 7 }),
            7
        );
        let hang = std::panic::catch_unwind(|| {
            bounded(
                Duration::from_millis(20),
                "a pending future",
                std::future::pending::<()>(),
            )
        });
        let message = hang.unwrap_err();
        let text = message
            .downcast_ref::<String>()
            .map(String::as_str)
            .unwrap_or_default();
        assert!(text.contains("a pending future did not finish"), "{text}");
    }

    #[test]
    fn a_guard_kills_its_child_and_reads_its_first_line() {
        let mut child = ChildGuard::spawn(
            Command::new("sh")
                .args(["-c", "echo ready; sleep 30"])
                .stdout(std::process::Stdio::piped()),
        )
        .unwrap();
        assert_eq!(child.first_line(Duration::from_secs(10)), "ready\n");
        child.kill();
        assert!(child.0.try_wait().unwrap().is_some(), "killed and reaped");
    }
}
