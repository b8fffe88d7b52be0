//! A robot frame's packed form, for laws in other processes: the frame's layout (names, types,
//! Jacobian mappings and shapes, effector ranges) as JSON, which repeats from frame to frame,
//! then every number of the frame as a little-endian `f64`. A publisher writes the layout's
//! bytes again only when it changes (a sensor's value comes or goes); a subscriber parses and
//! checks a layout only when its bytes differ from the last one's. Packing and unpacking a frame
//! is then mostly copying numbers: for Dexter about 2.6 kB against the JSON envelope's 5.4 kB.
//!
//! The body (after the runtime's header, see [`Packing`]):
//!
//! | bytes | what |
//! |---|---|
//! | 4 | the layout's length `n`, u32 little-endian |
//! | `n` | the layout, UTF-8 JSON ([`PackedLayout`]) |
//! | the rest | the values, f64 little-endian, in the layout's order (below) |
//!
//! The values: the frame's `time`; then for each sensor in the layout's order its `value` (as
//! many numbers as the layout says, none when it is `null`) and each of its Jacobians' entries,
//! row by row; then for each effector its `position`, its `target`, `holding` (1 or 0) and its
//! `time`. A sensor's `time` is the frame's. Every value is finite, as in JSON.

use std::collections::BTreeMap;

use cb_runtime::node::{Packing, Refused};
use cb_services::math::DMatrix;
use cb_services::{ResourceName, Signal, SignalType};
use serde::{Deserialize, Serialize};

use crate::contract::{EffectorStatus, Range};
use crate::robot::{RobotFrame, Sensed, SensorReading};

/// What a packed frame holds, in order: the JSON at the start of its body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackedLayout {
    pub sensors: Vec<SensorSlot>,
    pub effectors: Vec<EffectorSlot>,
    /// The frame's `planning_revision` (absent while it is 0).
    #[serde(default, skip_serializing_if = "crate::contract::is_zero")]
    pub planning_revision: u64,
}

/// A sensor's or reference's place in a packed frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSlot {
    pub name: String,
    #[serde(rename = "type")]
    pub ty: SignalType,
    /// The effectors its Jacobians are declared for.
    pub maps: Vec<String>,
    /// How many numbers its value has; `null` when the value is absent (out of view, lost).
    pub value: Option<usize>,
    /// The Jacobians this frame carries, in order.
    pub jacobians: Vec<JacobianSlot>,
}

/// One Jacobian's place: its effector and shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JacobianSlot {
    pub effector: String,
    pub rows: usize,
    pub cols: usize,
}

/// An effector's place, with what does not change from step to step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EffectorSlot {
    pub name: String,
    #[serde(rename = "type")]
    pub ty: SignalType,
    pub ranges: Vec<Range>,
    pub watchdog: f64,
    /// How many numbers its `position` has, and its `target`.
    pub position: usize,
    pub target: usize,
}

impl PackedLayout {
    fn of(frame: &RobotFrame) -> Self {
        let sensors = frame
            .sensors
            .iter()
            .map(|(name, r)| SensorSlot {
                name: name.to_string(),
                ty: r.ty.clone(),
                maps: r.maps.iter().map(ToString::to_string).collect(),
                value: r.sensed.value.as_ref().map(|v| v.values().len()),
                jacobians: r
                    .sensed
                    .jacobians
                    .iter()
                    .map(|(e, j)| JacobianSlot {
                        effector: e.to_string(),
                        rows: j.nrows(),
                        cols: j.ncols(),
                    })
                    .collect(),
            })
            .collect();
        let effectors = frame
            .effectors
            .iter()
            .map(|(name, e)| EffectorSlot {
                name: name.to_string(),
                ty: e.ty.clone(),
                ranges: e.ranges.clone(),
                watchdog: e.watchdog,
                position: e.position.len(),
                target: e.target.len(),
            })
            .collect();
        Self {
            sensors,
            effectors,
            planning_revision: frame.planning_revision,
        }
    }

    /// Whether `frame` has this layout (compared in place: nothing allocated).
    fn fits(&self, frame: &RobotFrame) -> bool {
        let sensors = self.sensors.len() == frame.sensors.len()
            && self
                .sensors
                .iter()
                .zip(&frame.sensors)
                .all(|(slot, (name, r))| {
                    slot.name == name.as_str()
                        && slot.ty == r.ty
                        && slot.maps.len() == r.maps.len()
                        && slot.maps.iter().zip(&r.maps).all(|(a, b)| a == b.as_str())
                        && slot.value == r.sensed.value.as_ref().map(|v| v.values().len())
                        && slot.jacobians.len() == r.sensed.jacobians.len()
                        && slot
                            .jacobians
                            .iter()
                            .zip(&r.sensed.jacobians)
                            .all(|(s, (e, j))| {
                                s.effector == e.as_str()
                                    && s.rows == j.nrows()
                                    && s.cols == j.ncols()
                            })
                });
        sensors
            && self.planning_revision == frame.planning_revision
            && self.effectors.len() == frame.effectors.len()
            && self
                .effectors
                .iter()
                .zip(&frame.effectors)
                .all(|(slot, (name, e))| {
                    slot.name == name.as_str()
                        && slot.ty == e.ty
                        && slot.ranges == e.ranges
                        && slot.watchdog.to_bits() == e.watchdog.to_bits()
                        && slot.position == e.position.len()
                        && slot.target == e.target.len()
                })
    }
}

/// A layout checked and typed, for unpacking.
#[derive(Debug)]
struct Typed {
    sensors: Vec<TypedSensor>,
    effectors: Vec<(ResourceName, EffectorSlot)>,
    planning_revision: u64,
    /// How many numbers a frame of this layout has.
    values: usize,
}

#[derive(Debug)]
struct TypedSensor {
    name: ResourceName,
    ty: SignalType,
    maps: Vec<ResourceName>,
    value: Option<usize>,
    jacobians: Vec<(ResourceName, usize, usize)>,
}

impl Typed {
    fn check(layout: PackedLayout) -> Result<Self, Refused> {
        let name = |s: &str| ResourceName::new(s).map_err(Refused::new);
        let too_many = || Refused::new("a packed frame's layout holds more numbers than fit");
        let mut values: usize = 1;
        let mut add = |n: usize| -> Result<(), Refused> {
            values = values.checked_add(n).ok_or_else(too_many)?;
            Ok(())
        };
        let mut sensors = Vec::with_capacity(layout.sensors.len());
        for s in layout.sensors {
            if let Some(n) = s.value {
                if n != s.ty.dim() {
                    return Err(Refused::new(format!(
                        "`{}`: a {} value has {} numbers, the layout says {n}",
                        s.name,
                        s.ty,
                        s.ty.dim()
                    )));
                }
                add(n)?;
            }
            let mut jacobians = Vec::with_capacity(s.jacobians.len());
            for j in &s.jacobians {
                if !s.maps.contains(&j.effector) {
                    return Err(Refused::new(format!(
                        "`{}`: a Jacobian for `{}`, which it does not map to",
                        s.name, j.effector
                    )));
                }
                add(j.rows.checked_mul(j.cols).ok_or_else(too_many)?)?;
                jacobians.push((name(&j.effector)?, j.rows, j.cols));
            }
            sensors.push(TypedSensor {
                name: name(&s.name)?,
                maps: s.maps.iter().map(|m| name(m)).collect::<Result<_, _>>()?,
                ty: s.ty,
                value: s.value,
                jacobians,
            });
        }
        let mut effectors = Vec::with_capacity(layout.effectors.len());
        for e in layout.effectors {
            add(e.position)?;
            add(e.target)?;
            add(2)?;
            effectors.push((name(&e.name)?, e));
        }
        Ok(Self {
            sensors,
            effectors,
            planning_revision: layout.planning_revision,
            values,
        })
    }
}

/// The [`Packing`] of [`RobotFrame`]: the last layout, as its bytes and in the form each side
/// needs.
#[derive(Debug, Default)]
pub struct FramePacking {
    packed: Option<(PackedLayout, Vec<u8>)>,
    /// The last layout received: its bytes, parsed, and checked and typed.
    unpacked: Option<(Vec<u8>, PackedLayout, Typed)>,
    /// The last frame's numbers, read and checked (kept for its storage).
    numbers: Vec<f64>,
}

impl Packing<RobotFrame> for FramePacking {
    fn pack(&mut self, frame: &RobotFrame, out: &mut Vec<u8>) {
        if self.packed.as_ref().is_none_or(|(l, _)| !l.fits(frame)) {
            let layout = PackedLayout::of(frame);
            let bytes = serde_json::to_vec(&layout).expect("a layout always serializes");
            self.packed = Some((layout, bytes));
        }
        let (_, layout) = self.packed.as_ref().expect("set above");
        let n = u32::try_from(layout.len()).unwrap_or(u32::MAX);
        out.extend_from_slice(&n.to_le_bytes());
        out.extend_from_slice(layout);
        let mut put = |v: f64| out.extend_from_slice(&v.to_le_bytes());
        put(frame.time);
        for r in frame.sensors.values() {
            if let Some(v) = &r.sensed.value {
                v.values().iter().for_each(|&x| put(x));
            }
            for (_, j) in &r.sensed.jacobians {
                for row in j.row_iter() {
                    row.iter().for_each(|&x| put(x));
                }
            }
        }
        for e in frame.effectors.values() {
            e.position.iter().for_each(|&x| put(x));
            e.target.iter().for_each(|&x| put(x));
            put(if e.holding { 1.0 } else { 0.0 });
            put(e.time);
        }
    }

    fn unpack(&mut self, body: &[u8]) -> Result<RobotFrame, Refused> {
        self.read(body)?;
        let (_, _, typed) = self.unpacked.as_ref().expect("read sets it");
        build(typed, &self.numbers)
    }

    /// In place when `into` has this frame's layout (the same sensors, values, Jacobians and
    /// effectors, in order): only numbers are copied, nothing allocated.
    fn unpack_into(&mut self, body: &[u8], into: &mut RobotFrame) -> Result<(), Refused> {
        self.read(body)?;
        let (_, layout, typed) = self.unpacked.as_ref().expect("read sets it");
        if !layout.fits(into) {
            *into = build(typed, &self.numbers)?;
            return Ok(());
        }
        fill(typed, &self.numbers, into)
    }
}

impl FramePacking {
    /// Checks `body` against its layout (parsed and checked only when its bytes changed) and
    /// reads its numbers into `self.numbers`, each checked finite.
    fn read(&mut self, body: &[u8]) -> Result<(), Refused> {
        let Some((n, rest)) = body.split_first_chunk::<4>() else {
            return Err(Refused::new(
                "a packed frame's body is too short for its layout",
            ));
        };
        let n = u32::from_le_bytes(*n) as usize;
        if rest.len() < n {
            return Err(Refused::new(format!(
                "a packed frame's layout is {n} bytes, but only {} follow",
                rest.len()
            )));
        }
        let (layout, numbers) = rest.split_at(n);
        if self.unpacked.as_ref().is_none_or(|(b, _, _)| b != layout) {
            let parsed: PackedLayout = serde_json::from_slice(layout)
                .map_err(|e| Refused::new(format!("a packed frame's layout: {e}")))?;
            let typed = Typed::check(parsed.clone())?;
            self.unpacked = Some((layout.to_vec(), parsed, typed));
        }
        let (_, _, typed) = self.unpacked.as_ref().expect("set above");
        if numbers.len() != typed.values.saturating_mul(8) {
            return Err(Refused::new(format!(
                "a packed frame's layout has {} numbers ({} bytes), its values are {} bytes",
                typed.values,
                typed.values.saturating_mul(8),
                numbers.len()
            )));
        }
        self.numbers.clear();
        self.numbers.extend(
            numbers
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().expect("chunks of 8"))),
        );
        match self.numbers.iter().find(|x| !x.is_finite()) {
            Some(x) => Err(Refused::new(format!(
                "a packed frame holds a number that is not finite: {x}"
            ))),
            None => Ok(()),
        }
    }
}

/// Hands out a frame's numbers in order (their count was checked against the layout).
struct Numbers<'a>(std::slice::Iter<'a, f64>);

impl<'a> Numbers<'a> {
    fn take(&mut self, k: usize) -> &'a [f64] {
        let rest = self.0.as_slice();
        let (taken, _) = rest.split_at(k);
        self.0 = rest[k..].iter();
        taken
    }
}

/// A new frame of layout `typed` from its numbers.
fn build(typed: &Typed, numbers: &[f64]) -> Result<RobotFrame, Refused> {
    let mut values = Numbers(numbers.iter());
    let time = values.take(1)[0];
    let mut sensors = BTreeMap::new();
    for s in &typed.sensors {
        let value = match s.value {
            Some(k) => Some(
                Signal::new(s.ty.clone(), values.take(k))
                    .map_err(|e| Refused::new(format!("`{}`: {e}", s.name)))?,
            ),
            None => None,
        };
        let jacobians = s
            .jacobians
            .iter()
            .map(|(e, rows, cols)| {
                let m = DMatrix::from_row_slice(*rows, *cols, values.take(rows * cols));
                (e.clone(), m)
            })
            .collect();
        sensors.insert(
            s.name.clone(),
            SensorReading {
                ty: s.ty.clone(),
                maps: s.maps.clone(),
                sensed: Sensed { value, jacobians },
            },
        );
    }
    let mut effectors = BTreeMap::new();
    for (name, e) in &typed.effectors {
        let position = values.take(e.position).to_vec();
        let target = values.take(e.target).to_vec();
        let rest = values.take(2);
        effectors.insert(
            name.clone(),
            EffectorStatus {
                ty: e.ty.clone(),
                position,
                ranges: e.ranges.clone(),
                target,
                holding: rest[0] != 0.0,
                watchdog: e.watchdog,
                time: rest[1],
            },
        );
    }
    Ok(RobotFrame {
        time,
        sensors,
        effectors,
        planning_revision: typed.planning_revision,
    })
}

/// Copies a frame's numbers into `into`, which the layout of `typed` [`fits`](PackedLayout::fits).
fn fill(typed: &Typed, numbers: &[f64], into: &mut RobotFrame) -> Result<(), Refused> {
    let mut values = Numbers(numbers.iter());
    into.time = values.take(1)[0];
    for (s, reading) in typed.sensors.iter().zip(into.sensors.values_mut()) {
        if let (Some(k), Some(signal)) = (s.value, reading.sensed.value.as_mut()) {
            signal
                .set(values.take(k))
                .map_err(|e| Refused::new(format!("`{}`: {e}", s.name)))?;
        }
        for ((_, rows, cols), (_, m)) in s.jacobians.iter().zip(&mut reading.sensed.jacobians) {
            let entries = values.take(rows * cols);
            // Row by row on the wire, column-major in the matrix.
            for (r, row) in entries.chunks_exact(*cols).enumerate() {
                for (c, &x) in row.iter().enumerate() {
                    m[(r, c)] = x;
                }
            }
        }
    }
    for e in into.effectors.values_mut() {
        let (position, target) = (e.position.len(), e.target.len());
        e.position.copy_from_slice(values.take(position));
        e.target.copy_from_slice(values.take(target));
        let rest = values.take(2);
        e.holding = rest[0] != 0.0;
        e.time = rest[1];
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn name(s: &str) -> ResourceName {
        ResourceName::new(s).unwrap()
    }

    /// A frame of a two-joint arm: its joints, its hand's position with a Jacobian, a ball
    /// that is in view or not, and the arm's effector.
    fn frame(time: f64, ball_seen: bool) -> RobotFrame {
        let arm = SignalType::configuration("arm", 2);
        let joints = SensorReading {
            ty: arm.clone(),
            maps: vec![],
            sensed: Sensed {
                value: Some(Signal::new(arm.clone(), vec![0.1, -0.2]).unwrap()),
                jacobians: vec![],
            },
        };
        let hand = SensorReading {
            ty: SignalType::Position,
            maps: vec![name("arm")],
            sensed: Sensed {
                value: Some(Signal::new(SignalType::Position, vec![0.5, 0.25, 1.0 / 3.0]).unwrap()),
                jacobians: vec![(
                    name("arm"),
                    DMatrix::from_row_slice(3, 2, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0e-300]),
                )],
            },
        };
        let ball = SensorReading {
            ty: SignalType::Position,
            maps: vec![],
            sensed: Sensed {
                value: ball_seen
                    .then(|| Signal::new(SignalType::Position, vec![0.6, -0.1, 0.7]).unwrap()),
                jacobians: vec![],
            },
        };
        let effector = EffectorStatus {
            ty: arm,
            position: vec![0.1, -0.2],
            ranges: vec![
                Range {
                    lower: Some(-1.0),
                    upper: Some(1.0),
                },
                Range {
                    lower: None,
                    upper: Some(2.5),
                },
            ],
            target: vec![0.15, -0.25],
            holding: true,
            watchdog: 0.5,
            time,
        };
        RobotFrame {
            time,
            sensors: [
                (name("arm.joints"), joints),
                (name("ball"), ball),
                (name("hand.position"), hand),
            ]
            .into_iter()
            .collect(),
            effectors: [(name("arm"), effector)].into_iter().collect(),
            planning_revision: 0,
        }
    }

    fn pack(codec: &mut FramePacking, frame: &RobotFrame) -> Vec<u8> {
        let mut out = Vec::new();
        codec.pack(frame, &mut out);
        out
    }

    fn layout_of(body: &[u8]) -> &[u8] {
        let n = u32::from_le_bytes(body[..4].try_into().unwrap()) as usize;
        &body[4..4 + n]
    }

    #[test]
    fn a_frame_unpacks_to_itself_bit_for_bit_and_follows_its_layout_changes() {
        let (mut packer, mut unpacker) = (FramePacking::default(), FramePacking::default());
        for (time, seen) in [(0.01, true), (0.02, true), (0.03, false), (0.04, true)] {
            let f = frame(time, seen);
            let body = pack(&mut packer, &f);
            assert_eq!(unpacker.unpack(&body).unwrap(), f, "at {time}");
        }
        // The layout's bytes repeat while nothing comes or goes; the values follow it.
        let (a, b) = (
            pack(&mut packer, &frame(1.0, true)),
            pack(&mut packer, &frame(2.0, true)),
        );
        assert_eq!(layout_of(&a), layout_of(&b));
        assert_ne!(a, b);
        let gone = pack(&mut packer, &frame(3.0, false));
        assert_ne!(layout_of(&gone), layout_of(&a));
        let layout: PackedLayout = serde_json::from_slice(layout_of(&gone)).unwrap();
        let ball = layout.sensors.iter().find(|s| s.name == "ball").unwrap();
        assert_eq!(ball.value, None);
        // time, joints 2, ball 0, hand 3 + 6, arm 2 + 2 + holding + time.
        let values = (gone.len() - 4 - layout_of(&gone).len()) / 8;
        assert_eq!(values, 1 + 2 + 3 + 6 + 2 + 2 + 2);
    }

    /// A frame's planning revision travels in its layout: left out while it is 0 (the bytes
    /// of a robot whose grids never change stay as they were), the layout sent again once when
    /// it moves, and unpacked, in place too.
    #[test]
    fn the_planning_revision_travels_in_the_layout() {
        let (mut packer, mut unpacker) = (FramePacking::default(), FramePacking::default());
        let before = pack(&mut packer, &frame(0.01, true));
        assert!(!String::from_utf8_lossy(layout_of(&before)).contains("planning"));
        let mut moved = frame(0.02, true);
        moved.planning_revision = 3;
        let after = pack(&mut packer, &moved);
        assert_ne!(layout_of(&after), layout_of(&before));
        let layout: PackedLayout = serde_json::from_slice(layout_of(&after)).unwrap();
        assert_eq!(layout.planning_revision, 3);
        assert_eq!(unpacker.unpack(&after).unwrap(), moved);
        let mut into = frame(0.0, true);
        unpacker.unpack_into(&after, &mut into).unwrap();
        assert_eq!(into, moved);
        let mut again = moved.clone();
        again.time = 0.03;
        let next = pack(&mut packer, &again);
        assert_eq!(layout_of(&next), layout_of(&after));
        unpacker.unpack_into(&next, &mut into).unwrap();
        assert_eq!(into, again);
    }

    /// The JSON frame carries the revision too, left out while it is 0.
    #[test]
    fn the_planning_revision_is_in_the_json_frame_once_it_moves() {
        use cb_runtime::node::Message;
        let still = serde_json::to_value(frame(0.01, true).to_wire()).unwrap();
        assert!(still.get("planning_revision").is_none(), "{still}");
        let mut moved = frame(0.01, true);
        moved.planning_revision = 2;
        let json = serde_json::to_value(moved.to_wire()).unwrap();
        assert_eq!(json["planning_revision"], 2);
        let back = RobotFrame::from_wire(serde_json::from_value(json).unwrap()).unwrap();
        assert_eq!(back, moved);
    }

    /// Issue 13: a frame unpacked into the storage of an earlier one is the same, bit for bit,
    /// as one unpacked afresh, whether the earlier one had the same layout (numbers copied in
    /// place) or another (built again).
    #[test]
    fn a_frame_unpacked_in_place_is_the_frame() {
        let (mut packer, mut unpacker) = (FramePacking::default(), FramePacking::default());
        let mut into = frame(0.0, true);
        for (time, seen) in [
            (0.01, true),
            (0.02, true),
            (0.03, false),
            (0.04, false),
            (0.05, true),
        ] {
            let f = frame(time, seen);
            let body = pack(&mut packer, &f);
            unpacker.unpack_into(&body, &mut into).unwrap();
            assert_eq!(into, f, "at {time}");
        }
        let mut same = frame(9.0, true);
        let storage_same = same.sensors[&name("hand.position")].sensed.jacobians[0]
            .1
            .as_ptr();
        unpacker
            .unpack_into(&pack(&mut packer, &frame(0.06, true)), &mut same)
            .unwrap();
        assert_eq!(same, frame(0.06, true));
        assert_eq!(
            same.sensors[&name("hand.position")].sensed.jacobians[0]
                .1
                .as_ptr(),
            storage_same,
            "the same layout: numbers copied in place"
        );
        // A bad frame is refused in place too, and the next good one fills the storage.
        let good = pack(&mut packer, &frame(0.07, true));
        let e = unpacker
            .unpack_into(&good[..good.len() - 8], &mut same)
            .unwrap_err();
        assert!(e.to_string().contains("values are"), "{e}");
        unpacker.unpack_into(&good, &mut same).unwrap();
        assert_eq!(same, frame(0.07, true));
    }

    /// A packed body with its layout replaced by `layout` (the values kept).
    fn with_layout(body: &[u8], layout: &[u8]) -> Vec<u8> {
        let values = &body[4 + layout_of(body).len()..];
        let mut out = (layout.len() as u32).to_le_bytes().to_vec();
        out.extend_from_slice(layout);
        out.extend_from_slice(values);
        out
    }

    #[test]
    fn bad_packed_frames_are_refused_with_the_reason_and_good_ones_still_unpack() {
        let good = pack(&mut FramePacking::default(), &frame(0.5, true));
        let text = String::from_utf8(layout_of(&good).to_vec()).unwrap();
        let mut unpacker = FramePacking::default();
        let nan = {
            let mut b = good.clone();
            let at = 4 + layout_of(&good).len();
            b[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
            b
        };
        let cases: Vec<(Vec<u8>, &str)> = vec![
            (vec![], "too short"),
            (vec![255, 255, 255, 255, b'{'], "only 1 follow"),
            (with_layout(&good, b"{]"), "layout"),
            (
                with_layout(&good, br#"{"sensors":[],"effectors":[],"x":1}"#),
                "unknown field",
            ),
            (good[..good.len() - 8].to_vec(), "values are"),
            ([&good[..], &[0u8; 8][..]].concat(), "values are"),
            (nan, "not finite"),
            (
                with_layout(&good, text.replace("\"value\":3", "\"value\":4").as_bytes()),
                "the layout says 4",
            ),
            (
                with_layout(
                    &good,
                    text.replace("\"effector\":\"arm\"", "\"effector\":\"leg\"")
                        .as_bytes(),
                ),
                "does not map to",
            ),
            (
                with_layout(
                    &good,
                    text.replace("\"name\":\"ball\"", "\"name\":\"a b\"")
                        .as_bytes(),
                ),
                "invalid resource name",
            ),
        ];
        for (bytes, reason) in cases {
            let e = unpacker.unpack(&bytes).unwrap_err().to_string();
            assert!(e.contains(reason), "{reason:?} not in {e:?}");
            assert_eq!(unpacker.unpack(&good).unwrap(), frame(0.5, true));
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        /// Whatever arrives, unpacking answers (a frame or a reason) and never panics: bytes
        /// at random, and good frames with bytes flipped or cut.
        #[test]
        fn unpacking_any_bytes_never_panics(
            noise in proptest::collection::vec(any::<u8>(), 0..512),
            flip in any::<prop::sample::Index>(),
            byte in any::<u8>(),
            cut in any::<prop::sample::Index>(),
        ) {
            let mut unpacker = FramePacking::default();
            let _ = unpacker.unpack(&noise);
            let good = pack(&mut FramePacking::default(), &frame(0.5, true));
            let mut flipped = good.clone();
            flipped[flip.index(good.len())] ^= byte;
            let _ = unpacker.unpack(&flipped);
            let _ = unpacker.unpack(&good[..cut.index(good.len())]);
            prop_assert_eq!(unpacker.unpack(&good).unwrap(), frame(0.5, true));
            // In place as well.
            let mut into = frame(0.25, true);
            let _ = unpacker.unpack_into(&noise, &mut into);
            let _ = unpacker.unpack_into(&flipped, &mut into);
            unpacker.unpack_into(&good, &mut into).unwrap();
            prop_assert_eq!(into, frame(0.5, true));
        }
    }
}
