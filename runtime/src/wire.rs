//! The wire format: key expressions and the versioned JSON envelope of every message.
//!
//! This module is the one home of everything a client in another language must speak; it is
//! documented, with examples, in `docs/PROTOCOL.md`. Payloads inside the envelope (service states)
//! belong to the services; the envelope only carries them as JSON values.

use std::fmt;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The envelope version this build speaks. A message with another `v` is refused.
pub const VERSION: u32 = 1;

/// The largest payload a service accepts, in bytes. Larger ones are refused unread.
pub const MAX_PAYLOAD: usize = 1 << 20;

/// The root of every key expression of the project.
pub const ROOT: &str = "cb";

/// A name segment of a URI (node, kind or name): ASCII letters, digits, `_`, `-`, `.`.
///
/// **Invariant**: 1 to 64 bytes of those characters, so it can stand in a key expression and
/// contains none of its special characters (`/ * $ ? # @`).
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(transparent)]
pub struct Segment(String);

impl Segment {
    pub fn new(s: impl Into<String>) -> Result<Self, WireError> {
        let s = s.into();
        let ok = !s.is_empty()
            && s.len() <= 64
            && s.chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
        if ok {
            Ok(Self(s))
        } else {
            Err(WireError::BadSegment(s))
        }
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl<'de> Deserialize<'de> for Segment {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Segment::new(String::deserialize(d)?).map_err(serde::de::Error::custom)
    }
}

impl fmt::Display for Segment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// The address of a service: `cb/<node>/<kind>/<name>`.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Uri {
    pub node: Segment,
    pub kind: Segment,
    pub name: Segment,
}

impl Uri {
    pub fn new(node: &str, kind: &str, name: &str) -> Result<Self, WireError> {
        Ok(Self {
            node: Segment::new(node)?,
            kind: Segment::new(kind)?,
            name: Segment::new(name)?,
        })
    }

    /// Parses `cb/<node>/<kind>/<name>`.
    pub fn parse(s: &str) -> Result<Self, WireError> {
        match s.split('/').collect::<Vec<_>>().as_slice() {
            [root, node, kind, name] if *root == ROOT => Self::new(node, kind, name),
            _ => Err(WireError::BadUri(s.to_string())),
        }
    }

    /// Where the service answers requests.
    pub fn key(&self) -> String {
        format!("{ROOT}/{}/{}/{}", self.node, self.kind, self.name)
    }

    /// Where the service publishes its state after every change.
    pub fn state_key(&self) -> String {
        format!("{}/@state", self.key())
    }

    /// Where the service streams its frames (a robot's state, once per control step).
    pub fn frame_key(&self) -> String {
        format!("{}/@frame", self.key())
    }

    /// Where the service streams its frames packed, for a frame type that has a packed form.
    pub fn packed_frame_key(&self) -> String {
        format!("{}/@frame/packed", self.key())
    }

    /// Where the service takes commands put to it (an effector's position targets).
    pub fn command_key(&self) -> String {
        format!("{}/@command", self.key())
    }

    /// The service's liveliness token.
    pub fn live_key(&self) -> String {
        format!("{ROOT}/@live/{}/{}/{}", self.node, self.kind, self.name)
    }

    /// Parses a liveliness token key back into the URI.
    pub fn from_live_key(s: &str) -> Result<Self, WireError> {
        match s.split('/').collect::<Vec<_>>().as_slice() {
            [root, "@live", node, kind, name] if *root == ROOT => Self::new(node, kind, name),
            _ => Err(WireError::BadUri(s.to_string())),
        }
    }
}

impl fmt::Display for Uri {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.key())
    }
}

/// All liveliness tokens of the project.
pub const LIVE_ALL: &str = "cb/@live/**";

/// A node's directory queryable.
pub fn directory_key(node: &Segment) -> String {
    format!("{ROOT}/@dir/{node}")
}

/// Every node's directory queryable.
pub const DIRECTORY_ALL: &str = "cb/@dir/*";

/// The identity and version of a service's contract (what its state means).
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Contract {
    pub name: String,
    pub version: u32,
}

/// An operation on a service.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Operation {
    /// Read the state.
    Get,
    /// Replace the whole state.
    Replace { state: Value },
    /// Merge a JSON merge patch (RFC 7386) into the state.
    Update { patch: Value },
    /// Where state-change notifications are published.
    Subscribe,
    /// Contract, type and status.
    Lookup,
    /// Stop the service.
    Drop,
}

impl Operation {
    pub fn name(&self) -> &'static str {
        match self {
            Self::Get => "get",
            Self::Replace { .. } => "replace",
            Self::Update { .. } => "update",
            Self::Subscribe => "subscribe",
            Self::Lookup => "lookup",
            Self::Drop => "drop",
        }
    }
}

/// A request: `{"v": 1, "op": "...", ...}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Request {
    pub v: u32,
    #[serde(flatten)]
    pub op: Operation,
}

impl Request {
    pub fn new(op: Operation) -> Self {
        Self { v: VERSION, op }
    }
}

/// The machine-readable kind of an error reply.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum ErrorCode {
    /// The payload is not JSON (or not UTF-8, or has NaN/inf, which JSON cannot carry).
    BadJson,
    /// JSON, but not a request of this version's schema.
    BadRequest,
    /// The `op` is not one of the operations.
    UnknownOp,
    /// The `v` is a number other than [`VERSION`].
    UnsupportedVersion,
    /// Larger than [`MAX_PAYLOAD`].
    TooLarge,
    /// The new state was refused (wrong shape, wrong dimension, out of range); the old one stays.
    InvalidState,
    /// No such service.
    NotFound,
    /// The service does not allow this operation from a client (a robot's own services refuse
    /// `drop`).
    Forbidden,
    /// The service was dropped.
    Dropped,
    /// No answer in time.
    Timeout,
    /// The service failed while handling the request.
    Internal,
}

/// An error reply's body.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ErrorBody {
    pub code: ErrorCode,
    pub message: String,
}

/// A reply: `{"v": 1, "ok": <value>}` or `{"v": 1, "error": {"code": "...", "message": "..."}}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reply {
    pub v: u32,
    #[serde(flatten)]
    pub outcome: Outcome,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Ok(Value),
    Error(ErrorBody),
}

impl Reply {
    pub fn ok(value: Value) -> Self {
        Self {
            v: VERSION,
            outcome: Outcome::Ok(value),
        }
    }

    pub fn error(code: ErrorCode, message: impl Into<String>) -> Self {
        Self {
            v: VERSION,
            outcome: Outcome::Error(ErrorBody {
                code,
                message: message.into(),
            }),
        }
    }

    pub fn into_result(self) -> Result<Value, ErrorBody> {
        match self.outcome {
            Outcome::Ok(v) => Ok(v),
            Outcome::Error(e) => Err(e),
        }
    }
}

/// A state-change notification on `<uri>/@state`: `{"v": 1, "seq": n, "state": <value>}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Notification {
    pub v: u32,
    /// Increases by one with every change of this service's state.
    pub seq: u64,
    pub state: Value,
}

/// A frame or a command as it travels: `{"v": 1, "seq": n, "state": <value>}`, a notification's
/// shape. Written from a borrowed value, so encoding copies nothing first.
#[derive(Serialize)]
struct Envelope<'a, W> {
    v: u32,
    seq: u64,
    state: &'a W,
}

/// The same envelope as read (a sender may leave `seq` out; it is then 0).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Incoming<W> {
    v: serde_json::Number,
    #[serde(default)]
    seq: u64,
    state: W,
}

/// Encodes `state` in an envelope with `seq` (frames and commands).
pub fn encode_envelope<W: Serialize>(seq: u64, state: &W) -> Vec<u8> {
    encode(&Envelope {
        v: VERSION,
        seq,
        state,
    })
}

/// Decodes an envelope straight into its typed `state`; when that fails, the error names the
/// first thing wrong, in the order [`decode_request`] checks.
pub fn decode_envelope<W: DeserializeOwned>(bytes: &[u8]) -> Result<(u64, W), WireError> {
    if bytes.len() > MAX_PAYLOAD {
        return Err(WireError::TooLarge { size: bytes.len() });
    }
    match serde_json::from_slice::<Incoming<W>>(bytes) {
        Ok(m) if m.v.as_f64() == Some(f64::from(VERSION)) => Ok((m.seq, m.state)),
        Ok(m) => Err(WireError::Version { got: m.v }),
        Err(typed) => {
            let mut value = decode_value(bytes)?;
            let Some(obj) = value.as_object_mut() else {
                return Err(WireError::Schema("an envelope is a JSON object".into()));
            };
            check_version(obj)?;
            Err(WireError::Schema(typed.to_string()))
        }
    }
}

/// What a service tells about itself (the `lookup` reply, and a directory entry).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ServiceInfo {
    pub uri: Uri,
    pub contract: Contract,
    /// The type of what the service serves (for a sensor, its signal type), as the service names it.
    #[serde(rename = "type")]
    pub ty: String,
    pub status: Status,
}

/// A service's status.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Running,
    Dropped,
}

/// Trace context carried in a request's Zenoh attachment as a W3C `traceparent` string
/// (`00-<32 hex trace id>-<16 hex parent span id>-01`), so that one request shows as one trace in
/// every process it crosses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TraceContext {
    pub trace_id: u128,
    pub span_id: u64,
}

impl TraceContext {
    /// A new trace with fresh ids (random, from the standard library's hasher seeds).
    pub fn new_root() -> Self {
        use std::hash::{BuildHasher, Hasher};
        let word = || {
            let mut h = std::collections::hash_map::RandomState::new().build_hasher();
            h.write_u64(NEXT_TRACE.fetch_add(1, std::sync::atomic::Ordering::Relaxed));
            h.finish()
        };
        Self {
            trace_id: (u128::from(word()) << 64) | u128::from(word()),
            span_id: word(),
        }
    }

    /// A child span of the same trace.
    pub fn child(&self) -> Self {
        Self {
            trace_id: self.trace_id,
            span_id: Self::new_root().span_id,
        }
    }

    pub fn trace_hex(&self) -> String {
        let mut hex = [0u8; 32];
        write_hex(self.trace_id, &mut hex);
        String::from_utf8(hex.to_vec()).expect("hex digits are ASCII")
    }

    /// The `traceparent`. Every command and frame carries one, so it is written digit by digit:
    /// a third of the time `format!`'s hex of a `u128` takes.
    pub fn to_traceparent(&self) -> String {
        let mut text = *b"00-00000000000000000000000000000000-0000000000000000-01";
        write_hex(self.trace_id, &mut text[3..35]);
        write_hex(u128::from(self.span_id), &mut text[36..52]);
        String::from_utf8(text.to_vec()).expect("hex digits are ASCII")
    }

    /// Parses a `traceparent`; `None` when it is not one (the request is then traced on its own).
    pub fn parse(s: &str) -> Option<Self> {
        let parts: Vec<&str> = s.trim().split('-').collect();
        match parts.as_slice() {
            ["00", trace, span, _flags] if trace.len() == 32 && span.len() == 16 => {
                let trace_id = u128::from_str_radix(trace, 16).ok()?;
                let span_id = u64::from_str_radix(span, 16).ok()?;
                (trace_id != 0 && span_id != 0).then_some(Self { trace_id, span_id })
            }
            _ => None,
        }
    }
}

static NEXT_TRACE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

/// `value`'s lowest `out.len()` hex digits into `out`, most significant first, in lower case.
fn write_hex(value: u128, out: &mut [u8]) {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let n = out.len();
    for (k, digit) in out.iter_mut().enumerate() {
        *digit = DIGITS[((value >> (4 * (n - 1 - k))) & 0xf) as usize];
    }
}

/// Why a message could not be read or an address could not be made.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WireError {
    #[error("payload of {size} bytes is larger than the limit of {MAX_PAYLOAD}")]
    TooLarge { size: usize },
    #[error("payload is not JSON: {0}")]
    NotJson(String),
    #[error("unknown operation `{0}`")]
    UnknownOp(String),
    #[error("unsupported envelope version {got}; this node speaks {VERSION}")]
    Version { got: serde_json::Number },
    #[error("not a valid message: {0}")]
    Schema(String),
    #[error("invalid URI segment `{0}`: 1 to 64 ASCII letters, digits, `_`, `-` or `.`")]
    BadSegment(String),
    #[error("invalid URI `{0}`: expected cb/<node>/<kind>/<name>")]
    BadUri(String),
}

impl WireError {
    pub fn code(&self) -> ErrorCode {
        match self {
            Self::TooLarge { .. } => ErrorCode::TooLarge,
            Self::NotJson(_) => ErrorCode::BadJson,
            Self::UnknownOp(_) => ErrorCode::UnknownOp,
            Self::Version { .. } => ErrorCode::UnsupportedVersion,
            Self::Schema(_) | Self::BadSegment(_) | Self::BadUri(_) => ErrorCode::BadRequest,
        }
    }
}

const OPS: [&str; 6] = ["get", "replace", "update", "subscribe", "lookup", "drop"];

/// Decodes a request, checking size, JSON, version, operation and schema in that order, so the
/// error names the first thing wrong.
pub fn decode_request(bytes: &[u8]) -> Result<Request, WireError> {
    let mut value = decode_value(bytes)?;
    let Some(obj) = value.as_object_mut() else {
        return Err(WireError::Schema("a request is a JSON object".into()));
    };
    check_version(obj)?;
    match obj.get("op").and_then(Value::as_str) {
        Some(op) if OPS.contains(&op) => {}
        Some(op) => return Err(WireError::UnknownOp(op.to_string())),
        None => return Err(WireError::Schema("`op` must be a string".into())),
    }
    serde_json::from_value(value).map_err(|e| WireError::Schema(e.to_string()))
}

/// Checks an envelope's `v`: a JSON number equal to [`VERSION`] (`1` and `1.0` are the same
/// number; JSON numbers are doubles), which is then written as the integer. Any other number is
/// [`WireError::Version`]; a missing or non-numeric `v` is [`WireError::Schema`].
fn check_version(obj: &mut serde_json::Map<String, Value>) -> Result<(), WireError> {
    match obj.get("v") {
        Some(Value::Number(n)) if n.as_f64() == Some(f64::from(VERSION)) => {
            obj.insert("v".into(), Value::from(VERSION));
            Ok(())
        }
        Some(Value::Number(n)) => Err(WireError::Version { got: n.clone() }),
        _ => Err(WireError::Schema(
            "`v` must be the envelope version, a number".into(),
        )),
    }
}

/// Decodes any JSON message of at most [`MAX_PAYLOAD`] bytes.
pub fn decode_value(bytes: &[u8]) -> Result<Value, WireError> {
    if bytes.len() > MAX_PAYLOAD {
        return Err(WireError::TooLarge { size: bytes.len() });
    }
    serde_json::from_slice(bytes).map_err(|e| WireError::NotJson(e.to_string()))
}

/// Decodes a reply (the client side).
pub fn decode_reply(bytes: &[u8]) -> Result<Reply, WireError> {
    let mut value = decode_value(bytes)?;
    let Some(obj) = value.as_object_mut() else {
        return Err(WireError::Schema("a reply is a JSON object".into()));
    };
    check_version(obj)?;
    serde_json::from_value(value).map_err(|e| WireError::Schema(e.to_string()))
}

/// Encodes any message.
pub fn encode(message: &impl Serialize) -> Vec<u8> {
    serde_json::to_vec(message).expect("wire messages are plain JSON values and always serialize")
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use serde_json::json;

    use super::*;

    fn value() -> impl Strategy<Value = Value> {
        let leaf = prop_oneof![
            Just(Value::Null),
            any::<bool>().prop_map(Value::from),
            any::<i64>().prop_map(Value::from),
            (-1e9f64..1e9).prop_map(Value::from),
            "[a-z0-9 ]{0,8}".prop_map(Value::from),
        ];
        leaf.prop_recursive(3, 16, 4, |inner| {
            prop_oneof![
                prop::collection::vec(inner.clone(), 0..4).prop_map(Value::from),
                prop::collection::btree_map("[a-z]{1,4}", inner, 0..4)
                    .prop_map(|m| Value::Object(m.into_iter().collect())),
            ]
        })
    }

    fn operation() -> impl Strategy<Value = Operation> {
        prop_oneof![
            Just(Operation::Get),
            value().prop_map(|state| Operation::Replace { state }),
            value().prop_map(|patch| Operation::Update { patch }),
            Just(Operation::Subscribe),
            Just(Operation::Lookup),
            Just(Operation::Drop),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, rng_seed: proptest::test_runner::RngSeed::Fixed(0xCB), ..ProptestConfig::default() })]

        #[test]
        fn requests_round_trip(op in operation()) {
            let r = Request::new(op);
            prop_assert_eq!(decode_request(&encode(&r)).unwrap(), r);
        }

        #[test]
        fn replies_and_notifications_round_trip(v in value(), ok in any::<bool>(), seq in any::<u64>()) {
            let reply = if ok { Reply::ok(v.clone()) } else { Reply::error(ErrorCode::InvalidState, "no") };
            prop_assert_eq!(decode_reply(&encode(&reply)).unwrap(), reply);
            let n = Notification { v: VERSION, seq, state: v };
            prop_assert_eq!(serde_json::from_slice::<Notification>(&encode(&n)).unwrap(), n);
        }

        #[test]
        fn service_infos_round_trip(node in "[a-z]{1,8}", name in "[a-z_]{1,8}", version in any::<u32>(), running in any::<bool>()) {
            let info = ServiceInfo {
                uri: Uri::new(&node, "sensor", &name).unwrap(),
                contract: Contract { name: name.clone(), version },
                ty: "position".into(),
                status: if running { Status::Running } else { Status::Dropped },
            };
            prop_assert_eq!(serde_json::from_slice::<ServiceInfo>(&encode(&info)).unwrap(), info);
        }

        /// The decoder never panics, whatever the bytes.
        #[test]
        fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
            let _ = decode_request(&bytes);
            let _ = decode_reply(&bytes);
        }

        /// Nor does arbitrary JSON.
        #[test]
        fn arbitrary_json_never_panics(v in value()) {
            let _ = decode_request(&encode(&v));
        }
    }

    #[test]
    fn each_bad_payload_gets_its_own_error() {
        let code = |b: &[u8]| decode_request(b).unwrap_err().code();
        assert_eq!(code(b"not json"), ErrorCode::BadJson);
        assert_eq!(
            code(b"{\"v\":1,\"op\":\"get\",\"x\":NaN}"),
            ErrorCode::BadJson
        );
        assert_eq!(
            code(b"{\"v\":1,\"op\":\"replace\",\"state\":1e999}"),
            ErrorCode::BadJson
        );
        assert_eq!(code(&vec![b' '; MAX_PAYLOAD + 1]), ErrorCode::TooLarge);
        assert_eq!(code(b"[1,2]"), ErrorCode::BadRequest);
        assert_eq!(code(b"{\"op\":\"get\"}"), ErrorCode::BadRequest);
        assert_eq!(
            code(b"{\"v\":2,\"op\":\"get\"}"),
            ErrorCode::UnsupportedVersion
        );
        // Issue 12: any number but 1 is another version; `1.0` is the number 1.
        for v in ["-1", "2.5", "-0.0", "1e308", "0", "18446744073709551617"] {
            let bytes = format!("{{\"v\":{v},\"op\":\"get\"}}");
            assert_eq!(code(bytes.as_bytes()), ErrorCode::UnsupportedVersion, "{v}");
        }
        for v in ["\"1\"", "null", "[1]", "true"] {
            let bytes = format!("{{\"v\":{v},\"op\":\"get\"}}");
            assert_eq!(code(bytes.as_bytes()), ErrorCode::BadRequest, "{v}");
        }
        assert_eq!(
            decode_request(br#"{"v":1.0,"op":"get"}"#).unwrap(),
            Request::new(Operation::Get)
        );
        assert!(
            decode_request(br#"{"v":1e308,"op":"get"}"#)
                .unwrap_err()
                .to_string()
                .contains("version 1e+308"),
            "the message names the version as sent"
        );
        assert_eq!(code(b"{\"v\":1,\"op\":\"explode\"}"), ErrorCode::UnknownOp);
        assert_eq!(code(b"{\"v\":1,\"op\":\"replace\"}"), ErrorCode::BadRequest);
        assert_eq!(
            decode_request(br#"{"v":1,"op":"get"}"#).unwrap().op,
            Operation::Get
        );
        assert_eq!(
            encode(&Request::new(Operation::Update {
                patch: json!({"a": 1})
            })),
            br#"{"v":1,"op":"update","patch":{"a":1}}"#
        );
        assert_eq!(
            encode(&Reply::error(ErrorCode::NotFound, "x")),
            br#"{"v":1,"error":{"code":"not_found","message":"x"}}"#
        );
    }

    #[test]
    fn a_traceparent_is_the_w3c_text_of_its_ids() {
        let cases = [
            (1u128, 1u64),
            (u128::MAX, u64::MAX),
            (
                0x0123_4567_89ab_cdef_fedc_ba98_7654_3210,
                0x00f0_0000_0000_0a0b,
            ),
        ];
        for (trace_id, span_id) in cases {
            let t = TraceContext { trace_id, span_id };
            assert_eq!(
                t.to_traceparent(),
                format!("00-{trace_id:032x}-{span_id:016x}-01")
            );
            assert_eq!(t.trace_hex(), format!("{trace_id:032x}"));
        }
        let t = TraceContext::new_root();
        assert_eq!(
            t.to_traceparent(),
            format!("00-{:032x}-{:016x}-01", t.trace_id, t.span_id)
        );
    }

    #[test]
    fn trace_context_round_trips_and_bad_ones_are_ignored() {
        let t = TraceContext::new_root();
        assert_eq!(TraceContext::parse(&t.to_traceparent()), Some(t));
        assert_eq!(t.child().trace_id, t.trace_id);
        assert_ne!(TraceContext::new_root().trace_id, t.trace_id);
        for bad in [
            "",
            "00-xyz-abc-01",
            "01-00000000000000000000000000000001-0000000000000001",
            "00-00000000000000000000000000000000-0000000000000001-01",
        ] {
            assert_eq!(TraceContext::parse(bad), None, "{bad}");
        }
    }

    #[test]
    fn uris_and_keys() {
        let u = Uri::new("dexter", "sensor", "hand_position").unwrap();
        assert_eq!(u.key(), "cb/dexter/sensor/hand_position");
        assert_eq!(Uri::parse(&u.key()).unwrap(), u);
        assert_eq!(Uri::from_live_key(&u.live_key()).unwrap(), u);
        for bad in [
            "cb/a/b",
            "xx/a/b/c",
            "cb/a/b/c/d",
            "cb/a*/b/c",
            "cb/a/@b/c",
            "cb//b/c",
        ] {
            assert!(Uri::parse(bad).is_err(), "{bad}");
        }
        assert!(Segment::new("x".repeat(65)).is_err());
    }

    #[test]
    fn envelopes_round_trip_and_name_what_is_wrong() {
        let bytes = encode_envelope(7, &vec![1.5, -2.0]);
        assert_eq!(bytes, br#"{"v":1,"seq":7,"state":[1.5,-2.0]}"#);
        assert_eq!(
            decode_envelope::<Vec<f64>>(&bytes).unwrap(),
            (7, vec![1.5, -2.0])
        );
        // `seq` may be left out; `1.0` is version 1.
        assert_eq!(
            decode_envelope::<Vec<f64>>(br#"{"v":1.0,"state":[]}"#).unwrap(),
            (0, vec![])
        );
        let code = |b: &[u8]| decode_envelope::<Vec<f64>>(b).unwrap_err().code();
        assert_eq!(code(b"nope"), ErrorCode::BadJson);
        assert_eq!(
            code(br#"{"v":2,"state":[]}"#),
            ErrorCode::UnsupportedVersion
        );
        assert_eq!(code(br#"{"v":"1","state":[]}"#), ErrorCode::BadRequest);
        assert_eq!(code(br#"{"v":1,"state":"x"}"#), ErrorCode::BadRequest);
        assert_eq!(code(br#"{"v":1,"state":[],"x":0}"#), ErrorCode::BadRequest);
        assert_eq!(code(br#"[1]"#), ErrorCode::BadRequest);
        let big = vec![b' '; MAX_PAYLOAD + 1];
        assert_eq!(code(&big), ErrorCode::TooLarge);
    }
}
