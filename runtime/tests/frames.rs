//! Frame streams and command inboxes: shared in a node, encoded once between nodes, the latest
//! frame for a slow subscriber, and bad commands refused while good ones are taken.
//!
//! Hermetic: unix-socket links only, multicast scouting off, explicit connect, every await under
//! a timeout; the client side runs on a current-thread runtime, as actix does.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use cb_runtime::node::{
    FramePublisher, FrameStream, Message, Node, NodeConfig, NodeError, PACKED_MAGIC, Packing,
    Refused, Unpacked, pack_frame, unpack_frame,
};
use cb_runtime::wire::Uri;
use cb_testkit::{bounded, socket};

const LIMIT: Duration = Duration::from_secs(10);

/// Conversions to the wire form, counted: a value that stays in its process is never converted.
static TO_WIRE: AtomicUsize = AtomicUsize::new(0);
/// Held by each test that encodes `Posture`: the in-process test counts encodings in
/// `TO_WIRE`, which a test running beside it on another thread would add to.
static POSTURE_WIRE: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A posture: three numbers, refused on arrival if any is negative.
#[derive(Clone, Debug, PartialEq)]
struct Posture(Vec<f64>);

impl Message for Posture {
    type Wire = Vec<f64>;
    type Packing = Unpacked;
    fn to_wire(&self) -> Vec<f64> {
        TO_WIRE.fetch_add(1, Ordering::Relaxed);
        self.0.clone()
    }
    fn from_wire(wire: Vec<f64>) -> Result<Self, Refused> {
        if wire.iter().any(|v| *v < 0.0) {
            return Err(Refused::new(format!("a posture is not negative: {wire:?}")));
        }
        Ok(Self(wire))
    }
}

fn uri(node: &str) -> Uri {
    Uri::new(node, "robot", "arm").unwrap()
}

#[test]
fn in_one_node_frames_and_commands_stay_typed_and_shared() {
    let _serial = POSTURE_WIRE.lock().unwrap_or_else(|e| e.into_inner());
    let node = Node::start(&NodeConfig::new("solo", &[&socket("solo")], &[])).unwrap();
    let taken = Arc::new(Mutex::new(Vec::new()));
    bounded(LIMIT, "in-process frames", async {
        let publisher = node.publish_frames::<Posture>(&uri("solo")).unwrap();
        let mut stream = node
            .subscribe_frames::<Posture>(&uri("solo"))
            .await
            .unwrap();
        assert!(stream.is_local());
        assert!(stream.latest().is_none(), "nothing published yet");
        let before = TO_WIRE.load(Ordering::Relaxed);
        let frame = Arc::new(Posture(vec![0.1, 0.2, 0.3]));
        assert_eq!(publisher.publish(Arc::clone(&frame)), 1);
        stream.changed().await;
        let got = stream.latest().unwrap();
        assert_eq!(got.seq, 1);
        assert!(Arc::ptr_eq(&got.frame, &frame), "shared, not copied");

        let log = Arc::clone(&taken);
        let _inbox = node
            .receive_commands::<Posture>(&uri("solo"), move |p| {
                log.lock().unwrap().push(p);
                Ok(())
            })
            .unwrap();
        let sender = node.command_sender::<Posture>(&uri("solo"));
        sender.send(Posture(vec![1.0, 2.0, 3.0])).unwrap();
        assert_eq!(
            TO_WIRE.load(Ordering::Relaxed),
            before,
            "nothing was encoded in the process"
        );

        // The same key with another message type is refused, not misread.
        #[derive(Debug)]
        struct Other;
        impl Message for Other {
            type Wire = ();
            type Packing = Unpacked;
            fn to_wire(&self) {}
            fn from_wire((): ()) -> Result<Self, Refused> {
                Ok(Other)
            }
        }
        let err = node
            .subscribe_frames::<Other>(&uri("solo"))
            .await
            .unwrap_err();
        assert!(matches!(err, NodeError::WrongMessage(_)), "{err}");
        assert!(matches!(
            node.publish_frames::<Posture>(&uri("solo")).unwrap_err(),
            NodeError::Taken(_)
        ));

        // A slow subscriber skips to the latest frame; the publisher never waits for it.
        for i in 0..1000 {
            publisher.publish(Arc::new(Posture(vec![f64::from(i); 3])));
        }
        let latest = stream.latest().unwrap();
        assert_eq!(latest.seq, 1001);
        assert_eq!(latest.frame.0[0], 999.0);
        assert_eq!(stream.skipped(), 999);

        // A publisher that goes closes its stream for subscribers of its node.
        drop(publisher);
        assert!(!stream.changed().await);
        assert!(stream.is_closed());
    });
    assert_eq!(*taken.lock().unwrap(), vec![Posture(vec![1.0, 2.0, 3.0])]);
}

/// Puts each of `bad` on `key`, waits until `stream` has counted them all as bad, then checks
/// that it takes the publisher's next frame, `next`.
async fn dropped_and_going_on<T: Message + PartialEq + std::fmt::Debug>(
    robot: &Node,
    key: String,
    bad: &[&[u8]],
    stream: &mut FrameStream<T>,
    publisher: &FramePublisher<T>,
    next: T,
) {
    let before = stream.bad();
    for b in bad {
        robot.session().put(key.clone(), b.to_vec()).await.unwrap();
    }
    while stream.bad() < before + bad.len() as u64 {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let next = Arc::new(next);
    let published = publisher.publish(Arc::clone(&next));
    let got = loop {
        if tokio::time::timeout(Duration::from_millis(100), stream.changed())
            .await
            .is_err()
        {
            // A put may be dropped on a full link rather than wait: publish it again.
            publisher.publish(Arc::clone(&next));
            continue;
        }
        let f = stream.latest().unwrap();
        if f.frame == next {
            break f;
        }
    };
    assert!(got.seq >= published, "{} < {published}", got.seq);
}

#[test]
fn between_nodes_frames_arrive_decoded_and_bad_commands_are_refused() {
    let _serial = POSTURE_WIRE.lock().unwrap_or_else(|e| e.into_inner());
    let link = socket("frames");
    let robot = Node::start(&NodeConfig::new("robot", &[&link], &[])).unwrap();
    let law = Node::start(&NodeConfig::new("law", &[], &[&link])).unwrap();
    let taken = Arc::new(Mutex::new(Vec::new()));
    bounded(LIMIT, "frames between nodes", async {
        let publisher = robot.publish_frames::<Posture>(&uri("robot")).unwrap();
        let mut stream = law
            .subscribe_frames::<Posture>(&uri("robot"))
            .await
            .unwrap();
        assert!(!stream.is_local());
        // The subscription takes a moment to reach the publisher.
        let mut i = 0.0;
        let got = loop {
            i += 1.0;
            publisher.publish(Arc::new(Posture(vec![i, 0.0, 0.0])));
            if tokio::time::timeout(Duration::from_millis(50), stream.changed())
                .await
                .is_ok()
            {
                break stream.latest().unwrap();
            }
        };
        assert!(got.frame.0[0] >= 1.0 && got.seq >= 1, "{got:?}");

        // Frames that do not decode or that the subscriber refuses are counted and dropped;
        // the stream goes on.
        let bad = [&b"{]"[..], br#"{"v":1,"seq":9,"state":[-1,0,0]}"#];
        let seven = Posture(vec![7.0, 0.0, 0.0]);
        dropped_and_going_on(
            &robot,
            uri("robot").frame_key(),
            &bad,
            &mut stream,
            &publisher,
            seven,
        )
        .await;

        // Commands across: good ones are taken, bad ones refused and counted.
        let log = Arc::clone(&taken);
        let inbox = robot
            .receive_commands::<Posture>(&uri("robot"), move |p| {
                if p.0.len() != 3 {
                    return Err(Refused::new(format!(
                        "a posture has 3 values, got {}",
                        p.0.len()
                    )));
                }
                log.lock().unwrap().push(p);
                Ok(())
            })
            .unwrap();
        let sender = law.command_sender::<Posture>(&uri("robot"));
        let key = uri("robot").command_key();
        let bad: [&[u8]; 5] = [
            b"not json",
            br#"{"v":2,"seq":1,"state":[1,2,3]}"#,
            br#"{"v":1,"seq":1,"state":[-1,2,3]}"#,
            br#"{"v":1,"seq":1,"state":[1,2]}"#,
            br#"{"v":1,"state":[1,2,3],"extra":true}"#,
        ];
        // Until the inbox's subscription has reached the law's node, puts go nowhere.
        while inbox.taken() == 0 {
            sender.send(Posture(vec![1.0, 2.0, 3.0])).unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        for b in bad {
            law.session().put(key.clone(), b.to_vec()).await.unwrap();
        }
        let good = br#"{"v":1.0,"state":[4,5,6]}"#;
        law.session().put(key.clone(), good.to_vec()).await.unwrap();
        while !taken
            .lock()
            .unwrap()
            .contains(&Posture(vec![4.0, 5.0, 6.0]))
        {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        assert_eq!(inbox.refused(), 5);
    });
}

#[test]
fn a_subscriber_that_never_reads_holds_nothing_up() {
    let _serial = POSTURE_WIRE.lock().unwrap_or_else(|e| e.into_inner());
    let link = socket("slow");
    let robot = Node::start(&NodeConfig::new("robot", &[&link], &[])).unwrap();
    let law = Node::start(&NodeConfig::new("law", &[], &[&link])).unwrap();
    bounded(LIMIT, "a slow subscriber", async {
        let publisher = robot.publish_frames::<Posture>(&uri("robot")).unwrap();
        let mut slow = law
            .subscribe_frames::<Posture>(&uri("robot"))
            .await
            .unwrap();
        while !slow.has_changed() {
            publisher.publish(Arc::new(Posture(vec![0.0; 3])));
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        slow.latest();
        // Ten thousand frames while the subscriber does not read: publishing never waits.
        for i in 0..10_000 {
            publisher.publish(Arc::new(Posture(vec![f64::from(i); 3])));
        }
        // The burst may fill the link, where puts are dropped rather than wait (congestion
        // control `Drop`): the last frame is published again until it gets through.
        let last = loop {
            publisher.publish(Arc::new(Posture(vec![1e6; 3])));
            if tokio::time::timeout(Duration::from_millis(50), slow.changed())
                .await
                .is_ok()
            {
                let f = slow.latest().unwrap();
                if f.frame.0[0] == 1e6 {
                    break f;
                }
            }
        };
        assert!(last.seq > 10_000, "{}", last.seq);
        assert!(
            slow.skipped() > 0,
            "frames were skipped for the slow subscriber"
        );
    });
}

/// Packs and unpacks, counted: a frame is packed only while someone elsewhere reads the packed
/// form, and unpacked once per node however many of its streams read it.
static PACKS: AtomicUsize = AtomicUsize::new(0);
static UNPACKS: AtomicUsize = AtomicUsize::new(0);

/// A posture with a packed form: its three numbers as little-endian f64s.
#[derive(Clone, Debug, PartialEq)]
struct Packed(Vec<f64>);

#[derive(Debug, Default)]
struct ThreeNumbers;

impl Packing<Packed> for ThreeNumbers {
    fn pack(&mut self, value: &Packed, out: &mut Vec<u8>) {
        PACKS.fetch_add(1, Ordering::Relaxed);
        value
            .0
            .iter()
            .for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    }
    fn unpack(&mut self, body: &[u8]) -> Result<Packed, Refused> {
        UNPACKS.fetch_add(1, Ordering::Relaxed);
        if body.len() != 24 {
            return Err(Refused::new(format!("24 bytes, not {}", body.len())));
        }
        let values = body
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
            .collect();
        Ok(Packed(values))
    }
}

impl Message for Packed {
    type Wire = Vec<f64>;
    type Packing = ThreeNumbers;
    fn to_wire(&self) -> Vec<f64> {
        self.0.clone()
    }
    fn from_wire(wire: Vec<f64>) -> Result<Self, Refused> {
        Ok(Self(wire))
    }
}

#[test]
fn a_type_with_a_packed_form_crosses_packed_and_its_json_stays_for_clients() {
    let link = socket("packed");
    let robot = Node::start(&NodeConfig::new("robot", &[&link], &[])).unwrap();
    let law = Node::start(&NodeConfig::new("law", &[], &[&link])).unwrap();
    bounded(LIMIT, "packed frames", async {
        let publisher = robot.publish_frames::<Packed>(&uri("robot")).unwrap();
        let before = PACKS.load(Ordering::Relaxed);
        for _ in 0..10 {
            publisher.publish(Arc::new(Packed(vec![0.0; 3])));
        }
        assert_eq!(
            PACKS.load(Ordering::Relaxed),
            before,
            "nobody reads it packed"
        );

        let mut stream = law.subscribe_frames::<Packed>(&uri("robot")).await.unwrap();
        // A client of the JSON form, as any language's would be.
        let json = law
            .session()
            .declare_subscriber(uri("robot").frame_key())
            .await
            .unwrap();
        // Both subscriptions take a moment to reach the publisher: publish until each form
        // has arrived.
        let (mut i, mut got, mut text) = (0.0, None, None);
        while got.is_none() || text.is_none() {
            i += 1.0;
            publisher.publish(Arc::new(Packed(vec![i, 0.1, -0.2])));
            if tokio::time::timeout(Duration::from_millis(50), stream.changed())
                .await
                .is_ok()
            {
                got = stream.latest();
            }
            if let Ok(Some(sample)) = json.try_recv() {
                text = Some(String::from_utf8(sample.payload().to_bytes().to_vec()).unwrap());
            }
        }
        let (got, text) = (got.unwrap(), text.unwrap());
        assert_eq!(got.frame.0[1..], [0.1, -0.2], "bit for bit");
        assert!(PACKS.load(Ordering::Relaxed) > before);
        assert!(text.starts_with(r#"{"v":1,"#), "{text}");

        // Packed frames that are not (another header, short, refused by the codec) are
        // counted and dropped; the stream goes on.
        let key = uri("robot").packed_frame_key();
        let mut wrong_body = PACKED_MAGIC.to_vec();
        wrong_body.extend_from_slice(&5u64.to_le_bytes());
        wrong_body.extend_from_slice(&[0; 16]);
        let bad = [&b"{}"[..], b"cbF1", &wrong_body];
        let seven = Packed(vec![7.0, 0.0, 0.0]);
        dropped_and_going_on(&robot, key, &bad, &mut stream, &publisher, seven).await;
    });
}

#[test]
fn streams_of_one_remote_publisher_in_a_node_share_one_decode() {
    let link = socket("shared");
    let robot = Node::start(&NodeConfig::new("robot", &[&link], &[])).unwrap();
    let law = Node::start(&NodeConfig::new("law", &[], &[&link])).unwrap();
    let arm = Uri::new("robot", "robot", "twin").unwrap();
    bounded(LIMIT, "shared decode", async {
        let publisher = robot.publish_frames::<Packed>(&arm).unwrap();
        let mut first = law.subscribe_frames::<Packed>(&arm).await.unwrap();
        let mut second = law.subscribe_frames::<Packed>(&arm).await.unwrap();
        while !first.has_changed() {
            publisher.publish(Arc::new(Packed(vec![0.0; 3])));
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        first.latest();
        second.latest();
        let before = UNPACKS.load(Ordering::Relaxed);
        for i in 1..=20 {
            publisher.publish(Arc::new(Packed(vec![f64::from(i), 0.0, 0.0])));
            for stream in [&mut first, &mut second] {
                while stream.latest().is_none_or(|f| f.frame.0[0] != f64::from(i)) {
                    stream.changed().await;
                }
            }
        }
        assert_eq!(
            UNPACKS.load(Ordering::Relaxed) - before,
            20,
            "one unpack a frame"
        );
        // Another type on the same key is refused, not misread.
        assert!(matches!(
            law.subscribe_frames::<Posture>(&arm).await.unwrap_err(),
            NodeError::WrongMessage(_)
        ));
        // The subscription lives while any stream of it does.
        drop(first);
        publisher.publish(Arc::new(Packed(vec![99.0, 0.0, 0.0])));
        while second.latest().is_none_or(|f| f.frame.0[0] != 99.0) {
            second.changed().await;
        }
    });
}

/// Two numbers packed as f64s, for the header tests (apart from `Packed`, whose packs and unpacks
/// other tests count).
#[derive(Debug, PartialEq)]
struct Pair([f64; 2]);

#[derive(Debug, Default)]
struct TwoNumbers;

impl Packing<Pair> for TwoNumbers {
    fn pack(&mut self, value: &Pair, out: &mut Vec<u8>) {
        value
            .0
            .iter()
            .for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    }
    fn unpack(&mut self, body: &[u8]) -> Result<Pair, Refused> {
        let (a, b) = body
            .split_at_checked(8)
            .filter(|(_, b)| b.len() == 8)
            .ok_or_else(|| Refused::new(format!("16 bytes, not {}", body.len())))?;
        let number = |b: &[u8]| f64::from_le_bytes(b.try_into().unwrap());
        Ok(Pair([number(a), number(b)]))
    }
}

impl Message for Pair {
    type Wire = [f64; 2];
    type Packing = TwoNumbers;
    fn to_wire(&self) -> [f64; 2] {
        self.0
    }
    fn from_wire(wire: [f64; 2]) -> Result<Self, Refused> {
        Ok(Self(wire))
    }
}

#[test]
fn a_packed_frame_is_its_header_then_its_body_and_bad_headers_are_refused() {
    let mut bytes = Vec::new();
    pack_frame(42, &Pair([0.5, -1.25]), &mut TwoNumbers, &mut bytes);
    assert_eq!(bytes[..4], PACKED_MAGIC);
    assert_eq!(bytes[4..12], 42u64.to_le_bytes());
    assert_eq!(bytes.len(), 12 + 16);
    let (seq, pair) = unpack_frame::<Pair>(&bytes, &mut TwoNumbers).unwrap();
    assert_eq!((seq, pair), (42, Pair([0.5, -1.25])));

    let refused = |bytes: &[u8]| unpack_frame::<Pair>(bytes, &mut TwoNumbers).unwrap_err();
    assert!(refused(&bytes[..3]).to_string().contains("too short"));
    assert!(refused(&bytes[..11]).to_string().contains("too short"));
    let mut other = bytes.clone();
    other[0] = b'x';
    assert!(refused(&other).to_string().contains("begins with"));
    assert!(
        refused(&bytes[..20])
            .to_string()
            .contains("16 bytes, not 8")
    );
    let huge = [&bytes[..12], &vec![0; cb_runtime::wire::MAX_PAYLOAD]].concat();
    assert!(refused(&huge).to_string().contains("at most"));
}
