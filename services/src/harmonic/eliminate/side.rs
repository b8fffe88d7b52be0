//! The second side of a split band, and the helper thread that eliminates it.

use std::ops::Range;
use std::sync::OnceLock;
use std::sync::mpsc::{self, TryRecvError};
use std::time::{Duration, Instant};

use super::part::Part;
use super::{SPIN, TooDense};

/// The second side of a split band, as sent to the other core and back: its buffers, the rows
/// of the band's matrix and right-hand side from the separator on, and what became of it.
#[derive(Debug, Default)]
pub(super) struct Side {
    pub(super) part: Part,
    /// The rows from the separator's first node on: `ptr[k - separator.start]` is where the
    /// band's row `k` starts in `col`, less where the separator's first row starts.
    ptr: Vec<u32>,
    col: Vec<u32>,
    b: Vec<f64>,
    /// The band's nodes, both sides and the separator.
    m: usize,
    degree: f64,
    separator: Range<usize>,
    pub(super) outcome: Option<Result<usize, TooDense>>,
}

impl Side {
    /// The band to take the second side of, after `separator`: only its rows from the
    /// separator on are copied.
    pub(super) fn prepare(
        &mut self,
        ptr: &[u32],
        col: &[u32],
        b: &[f64],
        degree: f64,
        separator: Range<usize>,
    ) {
        let first = separator.start;
        let base = ptr[first];
        self.ptr.clear();
        self.ptr.extend(ptr[first..].iter().map(|&p| p - base));
        self.col.clear();
        self.col.extend_from_slice(&col[base as usize..]);
        self.b.clear();
        self.b.extend_from_slice(&b[first..]);
        self.m = b.len();
        self.degree = degree;
        self.separator = separator;
        self.outcome = None;
    }

    /// Eliminates the nodes after the separator; the separator's nodes gather their couplings,
    /// excess and right-hand side from these alone (starting at 0).
    pub(super) fn run(&mut self) {
        let (m, sep, degree) = (self.m, self.separator.clone(), self.degree);
        let first = sep.start;
        self.part.reset(m);
        let (ptr, col) = (&self.ptr, &self.col);
        let row = |k: usize| &col[ptr[k - first] as usize..ptr[k - first + 1] as usize];
        for k in sep.end..m {
            let row = row(k);
            let excess = degree - row.len() as f64;
            self.part
                .load(k, row.iter().copied(), excess, self.b[k - first], true);
        }
        for k in sep.clone() {
            let theirs = row(k).iter().copied().filter(|&c| c as usize >= sep.end);
            self.part.load(k, theirs, 0.0, 0.0, false);
        }
        self.outcome = Some(self.part.run());
    }
}

/// Work for the other core's thread, in the order sent.
pub(super) enum Job {
    /// A side to eliminate and send back.
    Side(Box<Side>),
    /// Work of the solve's that needs no answer here (it sends its own, if any).
    Chore(Box<dyn FnOnce() + Send>),
}

/// The other core's thread, started with the first split band and ended with its eliminator.
#[derive(Debug)]
pub(super) struct Helper {
    pub(super) jobs: mpsc::Sender<Job>,
    pub(super) done: mpsc::Receiver<Box<Side>>,
}

impl Helper {
    pub(super) fn start() -> Option<Self> {
        static CORES: OnceLock<usize> = OnceLock::new();
        let cores =
            *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, usize::from));
        if cores < 2 {
            return None;
        }
        let (jobs, inbox) = mpsc::channel::<Job>();
        let (outbox, done) = mpsc::channel();
        std::thread::Builder::new()
            .name("cb-harmonic".into())
            .spawn(move || {
                // Spinning between jobs too: the next band's side comes within a
                // millisecond while a solve goes on, and a sleeping thread takes tens of
                // microseconds to wake (and costs the sender a wake-up call).
                while let Some(job) = spin_recv(&inbox, SPIN) {
                    match job {
                        Job::Side(mut side) => {
                            side.run();
                            if outbox.send(side).is_err() {
                                break;
                            }
                        }
                        Job::Chore(chore) => chore(),
                    }
                }
            })
            .ok()?;
        Some(Self { jobs, done })
    }

    /// The side sent last, back from the helper thread: this thread spins for up to
    /// [`SPIN`], then sleeps. `None` if the helper is gone.
    pub(super) fn receive(&self) -> Option<Box<Side>> {
        spin_recv(&self.done, SPIN)
    }
}

/// The next message of `rx`, spinning for up to `spin` before sleeping for it; `None` once
/// its sender is gone.
fn spin_recv<T>(rx: &mpsc::Receiver<T>, spin: Duration) -> Option<T> {
    let until = Instant::now() + spin;
    loop {
        match rx.try_recv() {
            Ok(message) => return Some(message),
            Err(TryRecvError::Disconnected) => return None,
            Err(TryRecvError::Empty) if Instant::now() < until => std::hint::spin_loop(),
            Err(TryRecvError::Empty) => return rx.recv().ok(),
        }
    }
}
