//! The second side of a split band, and the helper thread that eliminates it.

use std::ops::Range;
use std::sync::OnceLock;
use std::sync::mpsc::{self, TryRecvError};
use std::time::{Duration, Instant};

use super::part::Part;
use super::{SPIN, TooDense};

/// The second side of a split band, as sent to the other core and back: its buffers, the
/// band's matrix and right-hand side, and what became of it.
#[derive(Debug, Default)]
pub(super) struct Side {
    pub(super) part: Part,
    ptr: Vec<u32>,
    col: Vec<u32>,
    b: Vec<f64>,
    degree: f64,
    separator: Range<usize>,
    pub(super) outcome: Option<Result<usize, TooDense>>,
}

impl Side {
    /// The band to take the second side of, after `separator`.
    pub(super) fn prepare(
        &mut self,
        ptr: &[u32],
        col: &[u32],
        b: &[f64],
        degree: f64,
        separator: Range<usize>,
    ) {
        self.ptr.clear();
        self.ptr.extend_from_slice(ptr);
        self.col.clear();
        self.col.extend_from_slice(col);
        self.b.clear();
        self.b.extend_from_slice(b);
        self.degree = degree;
        self.separator = separator;
        self.outcome = None;
    }

    /// Eliminates the nodes after the separator; the separator's nodes gather their couplings,
    /// excess and right-hand side from these alone (starting at 0).
    pub(super) fn run(&mut self) {
        let m = self.b.len();
        let sep = self.separator.clone();
        self.part.reset(m);
        self.part
            .load_pivots(&self.ptr, &self.col, &self.b, self.degree, sep.end..m);
        for k in sep.clone() {
            let row = &self.col[self.ptr[k] as usize..self.ptr[k + 1] as usize];
            let theirs = row.iter().copied().filter(|&c| c as usize >= sep.end);
            self.part.load(k, theirs, 0.0, 0.0, false);
        }
        self.outcome = Some(self.part.run());
    }
}

/// The other core's thread, started with the first split band and ended with its eliminator.
#[derive(Debug)]
pub(super) struct Helper {
    pub(super) sides: mpsc::Sender<Side>,
    pub(super) done: mpsc::Receiver<Side>,
}

impl Helper {
    pub(super) fn start() -> Option<Self> {
        static CORES: OnceLock<usize> = OnceLock::new();
        let cores =
            *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, usize::from));
        if cores < 2 {
            return None;
        }
        let (sides, inbox) = mpsc::channel::<Side>();
        let (outbox, done) = mpsc::channel();
        std::thread::Builder::new()
            .name("cb-harmonic".into())
            .spawn(move || {
                // Spinning between sides too: the next band's side comes within a
                // millisecond while a solve goes on, and a sleeping thread takes tens of
                // microseconds to wake (and costs the sender a wake-up call).
                while let Some(mut side) = spin_recv(&inbox, SPIN) {
                    side.run();
                    if outbox.send(side).is_err() {
                        break;
                    }
                }
            })
            .ok()?;
        Some(Self { sides, done })
    }

    /// The side sent last, back from the helper thread. If it is not back yet, `idle` runs
    /// first (work of this thread's that the wait would otherwise waste); then this thread
    /// spins for up to [`SPIN`], then sleeps. `None` if the helper is gone.
    pub(super) fn receive(&self, idle: &mut dyn FnMut()) -> Option<Side> {
        match self.done.try_recv() {
            Ok(side) => return Some(side),
            Err(TryRecvError::Disconnected) => return None,
            Err(TryRecvError::Empty) => idle(),
        }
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
