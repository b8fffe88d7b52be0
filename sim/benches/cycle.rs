//! The control cycle, sensor -> control law -> effector, three ways on simulated Dexter running
//! the reach law (`joint_centring <| hooke(hand, stereo.red, arm)`, 7 DOF):
//!
//! 1. direct: read the robot, step the bound law, command the robot — function calls only;
//! 2. actors, one process: the simulator steps and publishes its frame; the law runner (on the
//!    node's arbiter, as a law's supervisor) reads it (shared, typed: nothing encoded), has each
//!    controller's actor evaluate it, joins their contributions, composes, and commands the
//!    effector's inbox directly;
//! 3. actors, two processes: the same runner against the simulator in a child process over
//!    Zenoh (unix socket). The child steps whenever a command arrives and publishes the frame,
//!    so one timed iteration is a whole cycle across the link and back; beside it, in the same
//!    run, a raw Zenoh put/subscribe ping-pong with the same payload sizes (a command out, a
//!    frame's bytes back) through the same link, the two in alternate blocks of 300 (the
//!    ratio of one after the other moved by 1.5x with the machine's speed).
//!
//! Each cycle is timed on its own; the program prints the rate, p50 and p99, and the ratios
//! against the direct call (and the ping-pong) measured in the same run. In 1 and 2 the
//! simulation steps between cycles, untimed. Then the law against a child paced at 1,000
//! frames a second: cycles run, frames skipped, and the pause before each cycle that skipped;
//! beside it, a bare thread sleeping to the same deadlines, and how often it woke a period late.
//!
//! (Learning episodes per second, on both paths, are the `episodes` bench's.)
//!
//! Run: `cargo bench -p cb-sim --bench cycle`

use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use cb_actors::RobotFrame;
use cb_actors::contract::ServiceKind;
use cb_actors::law::Snapshot;
use cb_actors::packing::FramePacking;
use cb_actors::{Cycle, LawConfig, LawRunner, Robot, syntax};
use cb_runtime::node::{
    Filter, Message, Node, NodeConfig, pack_frame, unpack_frame, unpack_frame_into,
};
use cb_runtime::wire::{Uri, encode_envelope};
use cb_services::BoundLaw;
use cb_services::ResourceName;
use cb_sim::{Model, Pace, Sim, SimConfig, SimHost};
use cb_testkit::{ChildGuard, block_on, socket};
use zenoh::Wait;

const CYCLES: usize = 3000;
const WARMUP: usize = 200;
/// Cycles of each block of the law and of the ping-pong across processes, taken in turn.
const BLOCK: usize = 300;
const LOCAL: &str = "joint_centring(right_arm.joints, right_arm) \
                     <| hooke(right_hand.position, stereo.red, right_arm)";

fn law_on(node: &str) -> String {
    format!(
        "joint_centring({node}/right_arm.joints, {node}/right_arm) \
         <| hooke({node}/right_hand.position, {node}/stereo.red, {node}/right_arm)"
    )
}

fn dexter() -> Sim {
    let mut sim = Sim::new(
        &Model::dexter(),
        Model::dexter().default_world(),
        SimConfig::default(),
    )
    .expect("dexter builds");
    sim.place("head", &[-0.35, 0.95]).expect("the head moves");
    sim
}

/// Keeps the arm moving: the ball hops between two places every 200 cycles, so the law never
/// rests on a converged posture.
fn hop(sim: &mut Sim, i: usize) {
    if i.is_multiple_of(200) {
        let y = if (i / 200).is_multiple_of(2) {
            -0.22
        } else {
            -0.12
        };
        let pose = cb_services::math::Isometry3::translation(0.58, y, 0.74);
        sim.world_mut()
            .set_pose("red_ball", pose)
            .expect("the ball exists");
    }
}

struct Figures {
    name: &'static str,
    times: Vec<f64>,
}

impl Figures {
    fn quantile(&self, q: f64) -> f64 {
        let mut t = self.times.clone();
        t.sort_by(f64::total_cmp);
        t[((t.len() - 1) as f64 * q).round() as usize]
    }
    fn mean(&self) -> f64 {
        self.times.iter().sum::<f64>() / self.times.len() as f64
    }
    fn print(&self, baseline: Option<&Figures>) {
        let (p50, p99, mean) = (self.quantile(0.5), self.quantile(0.99), self.mean());
        let ratio = baseline.map_or(String::new(), |b| {
            format!("  ({:.1}x direct at p50)", p50 / b.quantile(0.5))
        });
        println!(
            "{:<28} {:>9.0} cycles/s   p50 {:>8.1} us   p99 {:>8.1} us   jitter p99-p50 {:>8.1} us{ratio}",
            self.name,
            1.0 / mean,
            p50 * 1e6,
            p99 * 1e6,
            (p99 - p50) * 1e6
        );
    }
}

fn direct() -> Figures {
    let mut sim = dexter();
    let resources = sim.resources();
    let mut law = BoundLaw::bind(syntax::parse(LOCAL).unwrap(), &resources).unwrap();
    let effector = ResourceName::new("right_arm").unwrap();
    let mut times = Vec::with_capacity(CYCLES);
    let mut stepping = Duration::ZERO;
    for i in 0..CYCLES {
        hop(&mut sim, i);
        let t = Instant::now();
        let snapshot = Snapshot::of_robot(&sim, &resources);
        let step = law.step(&snapshot, 0.01).unwrap();
        for c in &step.commands {
            if c.effector == effector {
                sim.command(&c.effector, &c.position).unwrap();
            }
        }
        times.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        sim.step(2);
        stepping += t.elapsed();
    }
    let per_step = stepping.as_secs_f64() / (2 * CYCLES) as f64;
    println!(
        "simulation step (Dexter, all sensors): {:.1} us, {:.0} simulated seconds per wall second",
        per_step * 1e6,
        sim.config().dt / per_step
    );
    Figures {
        name: "direct function calls",
        times,
    }
}

fn in_process() -> Figures {
    let node = Arc::new(Node::start(&NodeConfig::new("dexter", &[&socket("local")], &[])).unwrap());
    let host = Arc::new(SimHost::start(&node, dexter(), Pace::Lockstep).unwrap());
    let law = syntax::parse(&law_on("dexter")).unwrap();
    // On the node's arbiter with the controllers' actors, as a law's supervisor runs.
    let (done, times) = tokio::sync::oneshot::channel();
    let (node2, host2) = (Arc::clone(&node), Arc::clone(&host));
    node.arbiter().spawn(async move {
        let mut runner = LawRunner::bind(node2, law, LawConfig::default())
            .await
            .unwrap();
        let mut times = Vec::with_capacity(CYCLES);
        let mut stepping = Vec::with_capacity(CYCLES);
        for i in 0..CYCLES {
            host2.with(|s| hop(s, i));
            let t = Instant::now();
            let cycle = runner.cycle().await;
            times.push(t.elapsed().as_secs_f64());
            assert!(matches!(cycle, Cycle::Stepped(_)), "{cycle:?}");
            let t = Instant::now();
            host2.step(2);
            stepping.push(t.elapsed().as_secs_f64());
        }
        stepping.sort_by(f64::total_cmp);
        println!(
            "  the robot's side of a cycle (two steps, the frame read and published in the node): \
             p50 {:.1} us",
            stepping[CYCLES / 2] * 1e6
        );
        let _ = done.send(times);
    });
    let times = block_on(times).expect("the law ran");
    Figures {
        name: "actors, one process",
        times,
    }
}

/// The bench's law node, connected to a child serving Dexter as `remote`, once the child's
/// robot is listed.
fn connect(link: &str) -> Arc<Node> {
    let node = Arc::new(Node::start(&NodeConfig::new("bench", &[], &[link])).unwrap());
    block_on(async {
        let filter = Filter {
            kind: Some(ServiceKind::Robot.to_string()),
            ..Filter::default()
        };
        let start = Instant::now();
        while node.lookup(&filter).await.unwrap().is_empty() {
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "the simulator did not come up"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
    node
}

fn child(mode: &str, link: &str) -> ChildGuard {
    ChildGuard::spawn(
        Command::new(std::env::current_exe().unwrap())
            .args([mode, link])
            .stdout(Stdio::null()),
    )
    .expect("the simulator process starts")
}

fn robot_uri() -> Uri {
    Uri::new("remote", "robot", "dexter").unwrap()
}

/// The law against a child that steps its simulation each time a command arrives and publishes
/// the frame: one iteration is one whole cycle (the frame over the link and decoded, the law
/// stepped, the command put back, the robot stepped and its frame published). Beside it, in
/// the same run, the raw Zenoh ping-pong with the same payloads (a command out, a frame back),
/// the two taken in alternate blocks of [`BLOCK`] so that a machine that changes speed during
/// the run (these shared ones do, by up to 1.5x) weighs on both alike.
fn across_processes() -> (Figures, Figures) {
    let link = socket("remote");
    let _guard = child("--react", &link);
    let node = connect(&link);
    let law = syntax::parse(&law_on("remote")).unwrap();
    let blocks = CYCLES.div_ceil(BLOCK);
    // The law and the bench take turns: the law's block done, then the ping-pong's.
    let (law_done, law_turns) = std::sync::mpsc::channel::<()>();
    let (pong_done, mut pong_turns) = tokio::sync::mpsc::unbounded_channel::<()>();
    // The law runs on its node's arbiter, as a law's supervisor does.
    let (node2, done) = (Arc::clone(&node), tokio::sync::oneshot::channel());
    node.arbiter().spawn(async move {
        let node = node2;
        let mut runner = LawRunner::bind(Arc::clone(&node), law, LawConfig::default())
            .await
            .unwrap();
        assert!(runner.has_frames(), "the law reads the robot's frames");
        let mut stream = node
            .subscribe_frames::<RobotFrame>(&robot_uri())
            .await
            .unwrap();
        let mut times = Vec::with_capacity(CYCLES);
        let mut stalls = 0;
        let mut in_law = Vec::with_capacity(CYCLES);
        for block in 0..=blocks {
            // The first block warms up; the first cycles of each block after a pause find
            // their frame waiting and are not timed.
            let (skip, timed) = if block == 0 { (WARMUP, 0) } else { (2, BLOCK) };
            let mut k = 0;
            while k < skip + timed {
                let t = Instant::now();
                // The law's first wait finds no frame (the robot published its first before
                // the law subscribed; the child steps again after 100 ms without a command):
                // only a wait after that is a command lost.
                if !runner.wait_frame(Some(Duration::from_millis(50))).await && block + k > 0 {
                    stalls += 1;
                }
                let woke = Instant::now();
                if matches!(runner.cycle().await, Cycle::Stepped(_)) {
                    if k >= skip {
                        times.push(t.elapsed().as_secs_f64());
                        in_law.push(woke.elapsed().as_secs_f64());
                    }
                    k += 1;
                }
            }
            if block < blocks {
                law_done.send(()).unwrap();
                pong_turns.recv().await.unwrap();
            }
        }
        in_law.sort_by(f64::total_cmp);
        println!(
            "  of which the law's cycle (frame in hand to command put): p50 {:.1} us",
            in_law[in_law.len() / 2] * 1e6
        );
        if stalls > 0 {
            println!("  ({stalls} cycles found no frame within 50 ms: a command was lost)");
        }
        // The payloads of one cycle, for the baseline: the frame as it crosses (packed).
        let latest = stream.latest().expect("frames arrived");
        let pack = |codec: &mut FramePacking| {
            let mut bytes = Vec::with_capacity(4096);
            pack_frame(latest.seq, &*latest.frame, codec, &mut bytes);
            bytes
        };
        let (mut packer, mut unpacker) = (FramePacking::default(), FramePacking::default());
        let bytes = pack(&mut packer);
        let frame_bytes = bytes.len();
        let json_bytes = encode_envelope(latest.seq, &latest.frame.to_wire()).len();
        // What the boundary costs: a frame packed, and unpacked back into its typed form (the
        // layout's bytes compared with the last frame's, then numbers copied); beside it the
        // JSON envelope (which clients read) both ways.
        let n = 1000;
        let per = |t: Instant| t.elapsed().as_secs_f64() / f64::from(n) * 1e6;
        let t = Instant::now();
        for _ in 0..n {
            std::hint::black_box(pack(&mut packer));
        }
        let packed = per(t);
        let t = Instant::now();
        for _ in 0..n {
            let bytes = std::hint::black_box(&bytes);
            std::hint::black_box(unpack_frame::<RobotFrame>(bytes, &mut unpacker).unwrap());
        }
        let unpacked = per(t);
        // Into the storage of an earlier frame, as a node's stream from elsewhere does.
        let mut into = unpack_frame::<RobotFrame>(&bytes, &mut unpacker).unwrap().1;
        let t = Instant::now();
        for _ in 0..n {
            let bytes = std::hint::black_box(&bytes);
            unpack_frame_into::<RobotFrame>(bytes, &mut unpacker, &mut into).unwrap();
            std::hint::black_box(&into);
        }
        let in_place = per(t);
        let t = Instant::now();
        for _ in 0..n {
            std::hint::black_box(encode_envelope(latest.seq, &latest.frame.to_wire()));
        }
        let encoded = per(t);
        let json = encode_envelope(latest.seq, &latest.frame.to_wire());
        let t = Instant::now();
        for _ in 0..n {
            let (_, wire) = cb_runtime::wire::decode_envelope::<<RobotFrame as Message>::Wire>(
                std::hint::black_box(&json),
            )
            .unwrap();
            std::hint::black_box(RobotFrame::from_wire(wire).unwrap());
        }
        let decoded = per(t);
        println!(
            "  a frame at the boundary, packed ({frame_bytes} bytes): packed in {packed:.1} us, \
             unpacked (checked, typed) in {unpacked:.1} us, in place in {in_place:.1} us; as JSON ({json_bytes} bytes): \
             encoded in {encoded:.1} us, decoded in {decoded:.1} us"
        );
        let _ = done.0.send(times);
    });
    // The payloads of the baseline: a 7-joint command out, a packed Dexter frame back (its
    // size is the layout's, the same for every frame).
    let command = cb_actors::contract::Command {
        command: vec![0.123_456_789_012_345; 7],
    };
    let command_bytes = encode_envelope(1, &command).len();
    let mut pingpong = PingPong::new(&node, command_bytes);
    let mut raw = Vec::with_capacity(CYCLES);
    for _ in 0..blocks {
        law_turns.recv().expect("the law ran its block");
        if pingpong.frame_bytes.is_none() {
            let mut stream = block_on(node.subscribe_frames::<RobotFrame>(&robot_uri())).unwrap();
            let latest = stream.latest().expect("frames arrived");
            let mut bytes = Vec::with_capacity(4096);
            pack_frame(
                latest.seq,
                &*latest.frame,
                &mut FramePacking::default(),
                &mut bytes,
            );
            println!(
                "  a packed Dexter frame is {} bytes on the wire; a 7-joint command {command_bytes}",
                bytes.len()
            );
            pingpong.frame_bytes = Some(bytes.len());
        }
        raw.extend(pingpong.block(BLOCK));
        pong_done.send(()).unwrap();
    }
    let times = block_on(done.1).expect("the law ran");
    (
        Figures {
            name: "actors, two processes",
            times,
        },
        Figures {
            name: "raw zenoh ping-pong",
            times: raw,
        },
    )
}

/// Raw Zenoh put/subscribe ping-pong over the same link: `out` bytes to the child, which
/// answers with as many bytes as asked (a frame's).
struct PingPong {
    rt: tokio::runtime::Runtime,
    ping: zenoh::pubsub::Publisher<'static>,
    pong: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    out: usize,
    frame_bytes: Option<usize>,
    warm: bool,
}

impl PingPong {
    fn new(node: &Node, out: usize) -> Self {
        let session = node.session().clone();
        // Raw Zenoh on a multi-thread runtime of its own, as a plain Zenoh user's would be.
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .unwrap();
        let (ping, pong) = rt.block_on(async {
            let pong = session.declare_subscriber("bench/pong").await.unwrap();
            let ping = session.declare_publisher("bench/ping").await.unwrap();
            (ping, pong)
        });
        Self {
            rt,
            ping,
            pong,
            out,
            frame_bytes: None,
            warm: false,
        }
    }

    /// `n` timed round trips (after a warm-up, the first time).
    fn block(&mut self, n: usize) -> Vec<f64> {
        let back = self.frame_bytes.expect("the frame's size is known");
        let mut payload = vec![b' '; self.out.max(8)];
        payload[..8].copy_from_slice(&(back as u64).to_le_bytes());
        let (ping, pong) = (&self.ping, &self.pong);
        let warmup = if self.warm { 2 } else { WARMUP };
        self.warm = true;
        self.rt.block_on(async {
            loop {
                ping.put(payload.clone()).await.unwrap();
                if tokio::time::timeout(Duration::from_millis(100), pong.recv_async())
                    .await
                    .is_ok()
                {
                    break;
                }
            }
            while pong.try_recv().ok().flatten().is_some() {}
            let mut times = Vec::with_capacity(n);
            for i in 0..n + warmup {
                let t = Instant::now();
                ping.put(payload.clone()).await.unwrap();
                pong.recv_async().await.unwrap();
                if i >= warmup {
                    times.push(t.elapsed().as_secs_f64());
                }
            }
            times
        })
    }
}

/// The law against a child paced at 1,000 frames a second (Dexter at five times real time):
/// cycles run and frames skipped over three seconds.
fn at_one_khz() {
    let link = socket("paced");
    let _guard = child("--paced", &link);
    let node = connect(&link);
    let law = syntax::parse(&law_on("remote")).unwrap();
    let (node2, done) = (Arc::clone(&node), tokio::sync::oneshot::channel::<()>());
    node.arbiter().spawn(async move {
        let mut runner = LawRunner::bind(node2, law, LawConfig::default())
            .await
            .unwrap();
        let warm = Instant::now();
        while warm.elapsed() < Duration::from_millis(500) {
            runner.wait_frame(Some(Duration::from_secs(1))).await;
            runner.cycle().await;
        }
        let (skipped, first) = (runner.skipped_frames(), runner.time());
        let (mut stepped, start) = (0u64, Instant::now());
        // Beside the law, over the same three seconds: a bare thread sleeping to 1 ms
        // deadlines, and when it woke more than a period late (the machine's scheduler).
        let sleeper = sleeper(start, Duration::from_millis(1), Duration::from_secs(3));
        // The pause before each cycle (from the start of the one before), and when each cycle
        // that skipped a frame came (since the start) after how long a pause.
        let (mut last, mut pauses, mut at_skips) = (Instant::now(), Vec::new(), Vec::new());
        while start.elapsed() < Duration::from_secs(3) {
            runner.wait_frame(Some(Duration::from_secs(1))).await;
            let before = runner.skipped_frames();
            let now = Instant::now();
            if matches!(runner.cycle().await, Cycle::Stepped(_)) {
                stepped += 1;
                let pause = now.duration_since(last).as_secs_f64() * 1e3;
                pauses.push(pause);
                if runner.skipped_frames() > before {
                    at_skips.push((now.duration_since(start).as_secs_f64(), pause));
                }
            }
            last = now;
        }
        let wall = start.elapsed().as_secs_f64();
        let simulated = runner.time().unwrap_or(0.0) - first.unwrap_or(0.0);
        println!(
            "robot paced at 1 kHz in another process: {stepped} cycles in {wall:.2} s ({:.0}/s), \
             {} frames skipped, {simulated:.2} s simulated",
            stepped as f64 / wall,
            runner.skipped_frames() - skipped,
        );
        pauses.sort_by(f64::total_cmp);
        let at = |q: f64| {
            pauses
                .get((q * pauses.len() as f64) as usize)
                .copied()
                .unwrap_or(0.0)
        };
        let shown = |v: &[(f64, f64)]| {
            let v: Vec<String> = v
                .iter()
                .map(|(t, p)| format!("{t:.3} s ({p:.2})"))
                .collect();
            v.join(", ")
        };
        println!(
            "  pause between cycles: p50 {:.3} ms, p99 {:.3} ms, longest {:.2} ms; the cycles \
             that skipped came at [{}] (ms since the cycle before)",
            at(0.5),
            at(0.99),
            pauses.last().copied().unwrap_or(0.0),
            shown(&at_skips),
        );
        let late = sleeper.join().expect("the sleeper ran");
        println!(
            "  beside it, a bare thread sleeping to 1 ms deadlines woke more than a period late \
             {} times: at [{}] (ms late)",
            late.len(),
            shown(&late),
        );
        let _ = done.0.send(());
    });
    block_on(done.1).expect("the law ran");
}

/// A thread that sleeps to each of `period`'s deadlines from `start` for `span`: when it woke
/// more than a period late (seconds since `start`) and by how much (ms).
fn sleeper(
    start: Instant,
    period: Duration,
    span: Duration,
) -> std::thread::JoinHandle<Vec<(f64, f64)>> {
    std::thread::spawn(move || {
        let (mut deadline, mut late) = (start, Vec::new());
        while deadline < start + span {
            deadline += period;
            if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            let by = Instant::now().duration_since(deadline);
            if by > period {
                let at = deadline.duration_since(start).as_secs_f64();
                late.push((at, by.as_secs_f64() * 1e3));
            }
        }
        late
    })
}

/// The child of [`across_processes`]: Dexter served as node `remote` in lockstep, stepped and
/// its frame published whenever a command arrives; and the raw ping-pong's echo.
fn react(link: &str) {
    let node = Node::start(&NodeConfig::new("remote", &[link], &[])).unwrap();
    let host = Arc::new(SimHost::start(&node, dexter(), Pace::Lockstep).unwrap());
    let key = Uri::new("remote", "effector", "right_arm")
        .unwrap()
        .command_key();
    let session = node.session().clone();
    let steps = Arc::new(AtomicUsize::new(0));
    let (stepper, counted) = (Arc::clone(&host), Arc::clone(&steps));
    let _declared = block_on(async move {
        let commands = session
            .declare_subscriber(key)
            .callback(move |_| {
                let i = counted.fetch_add(1, Ordering::Relaxed);
                stepper.with(|s| hop(s, i));
                stepper.step(2);
            })
            .await
            .unwrap();
        let pong = session.declare_publisher("bench/pong").await.unwrap();
        let echo = session
            .declare_subscriber("bench/ping")
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
                pong.put(vec![b' '; n]).wait().unwrap();
            })
            .await
            .unwrap();
        (commands, echo)
    });
    // A law that has no frame yet (it subscribed after the last one) sends no command: step
    // whenever no command came for a while, so the exchange starts (and restarts after a lost
    // command).
    let mut seen = usize::MAX;
    for _ in 0..6000 {
        std::thread::sleep(Duration::from_millis(100));
        let now = steps.load(Ordering::Relaxed);
        if now == seen {
            host.step(2);
        }
        seen = now;
    }
}

/// The child of [`at_one_khz`]: Dexter served as node `remote`, 1,000 frames a second.
fn paced(link: &str) {
    let node = Node::start(&NodeConfig::new("remote", &[link], &[])).unwrap();
    let _host = SimHost::start(&node, dexter(), Pace::Fast { factor: 5.0 }).unwrap();
    std::thread::sleep(Duration::from_secs(600));
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--react") {
        react(&args[i + 1]);
        return;
    }
    if let Some(i) = args.iter().position(|a| a == "--paced") {
        paced(&args[i + 1]);
        return;
    }
    println!("control cycle, Dexter reach law (2 controllers, 7 DOF), {CYCLES} cycles each");
    let d = direct();
    d.print(None);
    in_process().print(Some(&d));
    let (remote, raw) = across_processes();
    raw.print(None);
    remote.print(Some(&d));
    println!(
        "  two processes / raw ping-pong: p50 {:.2}x (target at most 1.5x), p99 {:.2}x (at most 3x)",
        remote.quantile(0.5) / raw.quantile(0.5),
        remote.quantile(0.99) / raw.quantile(0.99)
    );
    at_one_khz();
}
