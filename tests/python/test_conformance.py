"""A conformance suite for docs/PROTOCOL.md, written from the document as an outside client.

Each test checks one promise the document makes and is named after it, so a failure names the
broken promise. The suite starts its own simulated robots, `cb sim dexter` (path from $CB,
default target/debug/cb), one per test class, each on a free loopback port under its own node
name, and kills them at the end. Every Zenoh get has a timeout and every wait is a bounded poll.

Run: python -m unittest -v tests/python/test_conformance.py
"""

import json
import math
import os
import queue
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import unittest

import zenoh

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "examples", "python"))
import read_frames  # noqa: E402  (the documented reader of packed frames)

TIMEOUT = 10.0  # seconds: every Zenoh get, and every poll for a state to come
MIB = 1 << 20
NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
PREDICATE_CHARS = set("X-01")
PHASES = {"starting", "running", "quiescent", "lost", "stopped", "failed"}


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def encode(payload):
    """A request body: bytes as they are, anything else as JSON."""
    return payload if isinstance(payload, bytes) else json.dumps(payload).encode()


def type_text(signal_type):
    """The short text form of a signal type (PROTOCOL.md, Types)."""
    kind = signal_type["kind"]
    if kind == "configuration":
        return f"configuration({signal_type['chain']}, {signal_type['dof']})"
    if kind == "heading":
        return f"heading({signal_type['frame']})"
    if kind == "contact":
        return f"contact({signal_type['points']})"
    return kind


def type_dimension(signal_type):
    """How many values a signal of this type has, where the document says so."""
    kind = signal_type["kind"]
    return {
        "configuration": signal_type.get("dof"),
        "position": 3,
        "orientation": 4,
        "heading": 2,
        "contact": signal_type.get("points"),
    }.get(kind)


def is_number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


class Sim(unittest.TestCase):
    """A test class with its own `cb sim dexter` and a peer session connected to it only."""

    STORE = False  # serve a schema store (`--store DIR`) beside the robot
    _count = 0

    @classmethod
    def setUpClass(cls):
        Sim._count += 1
        cls.node = f"cf{os.getpid()}n{Sim._count}"
        cls.endpoint = f"tcp/127.0.0.1:{free_port()}"
        exe = os.environ.get("CB", "target/debug/cb")
        args = [exe, "sim", "dexter", "--listen", cls.endpoint, "--name", cls.node]
        cls.store_dir = None
        if cls.STORE:
            cls.store_dir = tempfile.mkdtemp(prefix="cbstore")
            args += ["--store", cls.store_dir]
        cls.sim = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            line = cls.sim.stdout.readline()
            assert line.startswith("serving dexter"), line
            # Keep reading what it prints, so a full pipe never blocks it.
            threading.Thread(target=lambda out: [None for _ in out], args=(cls.sim.stdout,), daemon=True).start()
            conf = zenoh.Config()
            conf.insert_json5("mode", '"peer"')
            conf.insert_json5("connect/endpoints", json.dumps([cls.endpoint]))
            conf.insert_json5("scouting/multicast/enabled", "false")
            cls.session = zenoh.open(conf)
            wanted = {f"cb/@live/{cls.node}/manager/laws", f"cb/@live/{cls.node}/effector/head"}
            if cls.STORE:
                wanted.add(f"cb/@live/{cls.node}/memory/schemas")
            deadline = time.monotonic() + TIMEOUT
            while not wanted <= cls.tokens():
                assert time.monotonic() < deadline, "the simulator did not come up"
                time.sleep(0.05)
        except BaseException:
            cls.sim.kill()
            cls.sim.wait()
            raise

    @classmethod
    def tearDownClass(cls):
        cls.session.close()
        cls.sim.kill()
        cls.sim.wait()
        if cls.store_dir:
            shutil.rmtree(cls.store_dir, ignore_errors=True)

    def setUp(self):
        self.assertIsNone(self.sim.poll(), "the simulator is still running")

    # ---- names ----

    @classmethod
    def uri(cls, kind, name):
        return f"cb/{cls.node}/{kind}/{name}"

    @classmethod
    def res(cls, name):
        """A resource name as a controller names it: `<node>/<name>`."""
        return f"{cls.node}/{name}"

    @property
    def manager(self):
        return self.uri("manager", "laws")

    # ---- discovery ----

    @classmethod
    def tokens(cls, keyexpr="cb/@live/**"):
        return {str(r.ok.key_expr) for r in cls.session.liveliness().get(keyexpr, timeout=TIMEOUT) if r.ok}

    def is_live(self, uri):
        token = "cb/@live/" + uri[len("cb/"):]
        return token in self.tokens(token)

    def directory(self, payload=None):
        """The entries of this node's directory (a get on `cb/@dir/<node>`, no payload)."""
        kwargs = {"timeout": TIMEOUT}
        if payload is not None:
            kwargs["payload"] = encode(payload)
        replies = list(self.session.get(f"cb/@dir/{self.node}", **kwargs))
        self.assertEqual(len(replies), 1, "one directory reply")
        self.assertIsNotNone(replies[0].ok, "the directory answers with a sample")
        reply = json.loads(replies[0].ok.payload.to_bytes())
        self.assertEqual(reply.get("v"), 1, reply)
        self.assertIsInstance(reply.get("ok"), list, reply)
        return reply["ok"]

    def entry(self, kind, name):
        found = [e for e in self.directory() if e["uri"]["kind"] == kind and e["uri"]["name"] == name]
        return found[0] if found else None

    # ---- requests ----

    def replies(self, key, payload, attachment=None):
        kwargs = {"payload": encode(payload), "timeout": TIMEOUT}
        if attachment is not None:
            kwargs["attachment"] = attachment
        return list(self.session.get(key, **kwargs))

    def check_reply(self, reply, what):
        """A controlbasis reply: an ordinary Zenoh reply holding one envelope."""
        self.assertIsNone(reply.err, f"{what}: no Zenoh error reply")
        self.assertIsNotNone(reply.ok, f"{what}: the reply is a sample")
        body = json.loads(reply.ok.payload.to_bytes())
        self.assertIsInstance(body, dict, what)
        self.assertEqual(body.get("v"), 1, f"{what}: {body}")
        self.assertNotIsInstance(body.get("v"), bool)
        self.assertEqual(("ok" in body) + ("error" in body), 1, f"{what}: exactly one of ok, error: {body}")
        if "error" in body:
            err = body["error"]
            self.assertIsInstance(err.get("code"), str, f"{what}: {body}")
            self.assertIsInstance(err.get("message"), str, f"{what}: {body}")
            self.assertTrue(err["message"].strip(), f"{what}: a non-empty message: {body}")
        return body

    def request(self, key, payload, attachment=None):
        """Exactly one reply, a valid envelope; returns it decoded."""
        rs = self.replies(key, payload, attachment)
        self.assertEqual(len(rs), 1, f"one reply from {key} to {encode(payload)[:80]!r}")
        return self.check_reply(rs[0], key)

    def ok(self, key, payload):
        body = self.request(key, payload)
        self.assertIn("ok", body, f"{key} <- {encode(payload)[:200]!r}")
        return body["ok"]

    def error(self, key, payload, code):
        body = self.request(key, payload)
        self.assertIn("error", body, f"{key} <- {encode(payload)[:200]!r}: expected {code}")
        self.assertEqual(body["error"]["code"], code, f"{key} <- {encode(payload)[:200]!r}: {body}")
        return body["error"]["message"]

    def get(self, key):
        return self.ok(key, {"v": 1, "op": "get"})

    def maybe_get(self, key):
        """The state, or None when nothing answers (a withdrawn service)."""
        rs = self.replies(key, {"v": 1, "op": "get"})
        if not rs:
            return None
        body = self.check_reply(rs[0], key)
        return body.get("ok")

    def update(self, key, patch):
        return self.request(key, {"v": 1, "op": "update", "patch": patch})

    def replace(self, key, state):
        return self.request(key, {"v": 1, "op": "replace", "state": state})

    def drop(self, key):
        return self.request(key, {"v": 1, "op": "drop"})

    # ---- notifications ----

    def first_notification(self, target, patch, got, wait=0.1):
        """Updates `target` with `patch` until a notification arrives in `got` (a subscription
        takes a moment to reach the publisher); returns that notification."""
        deadline = time.monotonic() + TIMEOUT
        while True:
            self.update(target, patch)
            try:
                return got.get(timeout=wait)
            except queue.Empty:
                self.assertLess(time.monotonic(), deadline, "no notification arrived")

    def drain(self, got):
        """Lets late notifications arrive, then forgets them."""
        time.sleep(0.1)
        while not got.empty():
            got.get()

    # ---- waiting ----

    def poll(self, fetch, done, what, timeout=TIMEOUT, interval=0.05):
        """Fetch until done(value); fail, with the last value, if that takes over `timeout`."""
        deadline = time.monotonic() + timeout
        while True:
            value = fetch()
            if done(value):
                return value
            if time.monotonic() > deadline:
                self.fail(f"{what}: not within {timeout} s; last seen {value!r}"[:3000])
            time.sleep(interval)

    # ---- laws ----

    def start_law(self, name, law, wait_listed=True):
        body = self.update(self.manager, {"start": {"name": name, "law": law}})
        self.assertIn("ok", body, body)
        self.addCleanup(self.stop_law_quietly, name)
        if wait_listed:
            return self.poll(lambda: self.get(self.manager), lambda m: name in m["laws"] or name in m["errors"],
                             f"law {name} listed by the manager")
        return body["ok"]

    def stop_law_quietly(self, name):
        try:
            self.session.get(self.manager, payload=encode({"v": 1, "op": "update", "patch": {"stop": name}}),
                             timeout=TIMEOUT).recv()
        except Exception:
            pass

    def law_status(self, name, done, what, timeout=TIMEOUT):
        return self.poll(lambda: self.maybe_get(self.uri("law", name)), lambda s: s is not None and done(s),
                         what, timeout)

    def running_law(self, name, law):
        """Start a law and wait until its service answers with a running (or later) status."""
        self.start_law(name, law)
        return self.law_status(name, lambda s: s["phase"] not in ("starting",), f"law {name} runs")

    def collect(self, key, count, timeout=TIMEOUT, decode=json.loads):
        """Subscribe to `key` and gather `count` notifications, each decoded by `decode`."""
        got = queue.Queue()
        sub = self.session.declare_subscriber(key, lambda sample: got.put(decode(sample.payload.to_bytes())))
        notes = []
        try:
            deadline = time.monotonic() + timeout
            while len(notes) < count:
                left = deadline - time.monotonic()
                if left <= 0:
                    self.fail(f"{len(notes)} of {count} notifications on {key} within {timeout} s")
                try:
                    notes.append(got.get(timeout=left))
                except queue.Empty:
                    pass
        finally:
            sub.undeclare()
        return notes


# ==============================================================================================
# Discovery
# ==============================================================================================


class Discovery(Sim):
    def test_each_service_has_a_liveliness_token_under_cb_live(self):
        tokens = self.tokens()
        for kind, name in [("sensor", "right_hand.position"), ("effector", "head"), ("potential", "hooke"),
                           ("reference", "stereo.red"), ("manager", "laws")]:
            self.assertIn(f"cb/@live/{self.node}/{kind}/{name}", tokens)

    def test_liveliness_token_keys_are_cb_live_node_kind_name(self):
        mine = [t for t in self.tokens() if t.startswith(f"cb/@live/{self.node}/")]
        self.assertTrue(mine)
        for token in mine:
            parts = token.split("/")
            self.assertEqual(len(parts), 5, token)
            self.assertEqual(parts[:2], ["cb", "@live"], token)

    def test_liveliness_subscriber_sees_tokens_come_and_go(self):
        got = queue.Queue()
        sub = self.session.liveliness().declare_subscriber(
            f"cb/@live/{self.node}/**", lambda s: got.put((str(s.key_expr), s.kind)))
        token = f"cb/@live/{self.node}/law/comego"
        try:
            time.sleep(0.2)
            self.start_law("comego", f"joint_centring({self.res('head.joints')}, {self.res('head')})")
            events = []
            deadline = time.monotonic() + TIMEOUT
            while (token, zenoh.SampleKind.PUT) not in events and time.monotonic() < deadline:
                try:
                    events.append(got.get(timeout=0.1))
                except queue.Empty:
                    pass
            self.assertIn((token, zenoh.SampleKind.PUT), events)
            self.update(self.manager, {"stop": "comego"})
            while (token, zenoh.SampleKind.DELETE) not in events and time.monotonic() < deadline:
                try:
                    events.append(got.get(timeout=0.1))
                except queue.Empty:
                    pass
            self.assertIn((token, zenoh.SampleKind.DELETE), events)
        finally:
            sub.undeclare()

    def test_names_are_1_to_64_of_the_allowed_characters(self):
        for e in self.directory():
            for part in ("node", "kind", "name"):
                self.assertRegex(e["uri"][part], NAME, e)

    def test_directory_entry_has_uri_contract_type_and_status(self):
        entries = self.directory()
        self.assertTrue(entries)
        for e in entries:
            self.assertEqual(set(e["uri"]), {"node", "kind", "name"}, e)
            self.assertEqual(e["uri"]["node"], self.node, e)
            self.assertIsInstance(e["contract"]["name"], str, e)
            self.assertIsInstance(e["contract"]["version"], int, e)
            self.assertIsInstance(e["type"], str, e)
            self.assertIn(e["status"], ("running", "dropped"), e)

    def test_wildcard_directory_get_answers_with_ok_envelopes_of_service_infos(self):
        entries = []
        for r in self.session.get("cb/@dir/*", timeout=TIMEOUT):
            body = self.check_reply(r, "cb/@dir/*")
            self.assertIn("ok", body, body)
            self.assertIsInstance(body["ok"], list, body)
            entries += body["ok"]
        mine = {(e["uri"]["kind"], e["uri"]["name"]) for e in entries if e["uri"]["node"] == self.node}
        self.assertIn(("sensor", "right_hand.position"), mine)
        self.assertIn(("manager", "laws"), mine)

    def test_directory_lists_every_live_service_and_only_those_running(self):
        live = {t[len("cb/@live/"):] for t in self.tokens() if t.startswith(f"cb/@live/{self.node}/")}
        running = {f"{e['uri']['node']}/{e['uri']['kind']}/{e['uri']['name']}"
                   for e in self.directory() if e["status"] == "running"}
        self.assertEqual(live, running)

    def _directory_uris(self, payload):
        return sorted((e["uri"]["kind"], e["uri"]["name"], e["status"]) for e in self.directory(payload))

    def test_directory_ignores_an_empty_payload(self):
        self.assertEqual(self._directory_uris(b""), self._directory_uris(None))

    def test_directory_ignores_a_garbage_payload(self):
        self.assertEqual(self._directory_uris(b"\xff garbage {"), self._directory_uris(None))

    def test_directory_ignores_a_request_payload(self):
        self.assertEqual(self._directory_uris({"v": 2, "op": "explode"}), self._directory_uris(None))

    def test_directory_ignores_an_oversized_payload(self):
        self.assertEqual(self._directory_uris(b"x" * (MIB + 10)), self._directory_uris(None))

    def test_control_basis_contracts_are_named_for_their_kind_at_version_1(self):
        contract = {"sensor": "cb.sensor", "effector": "cb.effector", "potential": "cb.potential",
                    "reference": "cb.reference", "manager": "cb.law_manager"}
        seen = set()
        for e in self.directory():
            kind = e["uri"]["kind"]
            if kind in contract:
                seen.add(kind)
                self.assertEqual(e["contract"], {"name": contract[kind], "version": 1}, e)
        self.assertEqual(seen, set(contract))

    def test_directory_type_is_the_text_form_of_the_signal_type(self):
        checked = 0
        for e in self.directory():
            if e["uri"]["kind"] in ("sensor", "reference", "effector"):
                state = self.get(self.uri(e["uri"]["kind"], e["uri"]["name"]))
                self.assertEqual(e["type"], type_text(state["type"]), (e, state["type"]))
                checked += 1
        self.assertGreater(checked, 0)

    def test_lookup_returns_the_service_info(self):
        info = self.ok(self.uri("sensor", "right_hand.position"), {"v": 1, "op": "lookup"})
        self.assertEqual(info, {"uri": {"node": self.node, "kind": "sensor", "name": "right_hand.position"},
                                "contract": {"name": "cb.sensor", "version": 1},
                                "type": "position", "status": "running"})

    def test_lookup_equals_the_directory_entry(self):
        for e in self.directory():
            info = self.ok(self.uri(e["uri"]["kind"], e["uri"]["name"]), {"v": 1, "op": "lookup"})
            self.assertEqual(info, e)

    def test_subscribe_returns_the_state_key(self):
        for kind, name in [("sensor", "head.joints"), ("effector", "head"), ("potential", "hooke"),
                           ("reference", "stereo.red"), ("manager", "laws")]:
            key = self.uri(kind, name)
            self.assertEqual(self.ok(key, {"v": 1, "op": "subscribe"}), key + "/@state")

    def test_unknown_service_gets_no_reply_not_found(self):
        for key in (self.uri("sensor", "no_such_sensor"), self.uri("law", "never_started"),
                    f"cb/no_such_node_{os.getpid()}/sensor/head.joints"):
            started = time.monotonic()
            rs = self.replies(key, {"v": 1, "op": "get"})
            self.assertEqual(rs, [], key)
            # Not found, not a timeout: the get ends with no reply, it is not left waiting.
            self.assertLess(time.monotonic() - started, TIMEOUT / 2, key)


# ==============================================================================================
# The envelope
# ==============================================================================================


class Envelope(Sim):
    @property
    def key(self):
        return self.uri("sensor", "right_hand.position")

    def test_v_1_is_accepted(self):
        self.assertEqual(self.ok(self.key, b'{"v": 1, "op": "get"}')["type"], {"kind": "position"})

    def test_v_1_0_is_the_same_number_and_accepted(self):
        for text in (b"1.0", b"1e0", b"10e-1", b"1.000"):
            with self.subTest(v=text):
                self.ok(self.key, b'{"v": ' + text + b', "op": "get"}')

    def test_any_other_number_is_unsupported_version(self):
        for text in (b"-1", b"2", b"2.5", b"-0.0", b"1e308", b"0", b"1.0000000000000002", b"0.9999999999999999"):
            with self.subTest(v=text):
                self.error(self.key, b'{"v": ' + text + b', "op": "get"}', "unsupported_version")

    def test_missing_v_is_bad_request(self):
        self.error(self.key, {"op": "get"}, "bad_request")

    def test_string_v_is_bad_request(self):
        self.error(self.key, {"v": "1", "op": "get"}, "bad_request")

    def test_null_v_is_bad_request(self):
        self.error(self.key, {"v": None, "op": "get"}, "bad_request")

    def test_non_number_v_is_bad_request(self):
        for v in (True, [1], {"v": 1}):
            with self.subTest(v=v):
                self.error(self.key, {"v": v, "op": "get"}, "bad_request")

    def test_request_that_is_not_an_object_is_bad_request(self):
        for payload in ([], [{"v": 1, "op": "get"}], 3, "get", None):
            with self.subTest(payload=payload):
                self.error(self.key, payload, "bad_request")

    def test_missing_op_is_bad_request(self):
        self.error(self.key, {"v": 1}, "bad_request")

    def test_missing_field_is_bad_request(self):
        self.error(self.key, {"v": 1, "op": "replace"}, "bad_request")
        self.error(self.key, {"v": 1, "op": "update"}, "bad_request")

    def test_payload_that_is_not_json_is_bad_json(self):
        for payload in (b"not json", b"{", b'{"v": 1, "op": "get"} trailing', b"{'v': 1, 'op': 'get'}"):
            with self.subTest(payload=payload):
                self.error(self.key, payload, "bad_json")

    def test_payload_that_is_not_utf8_is_bad_json(self):
        for payload in (b"\xff\xfe", b'{"v": 1, "op": "get", "x": "\xff"}'):
            with self.subTest(payload=payload):
                self.error(self.key, payload, "bad_json")

    def test_payload_holding_nan_or_infinity_is_bad_json(self):
        for number in (b"NaN", b"Infinity", b"-Infinity", b"1e400"):
            with self.subTest(number=number):
                self.error(self.key, b'{"v": 1, "op": "get", "x": ' + number + b"}", "bad_json")

    def test_empty_payload_is_bad_json(self):
        rs = list(self.session.get(self.key, timeout=TIMEOUT))
        self.assertEqual(len(rs), 1)
        body = self.check_reply(rs[0], self.key)
        self.assertEqual(body.get("error", {}).get("code"), "bad_json", body)

    def test_payload_over_1_mib_is_too_large(self):
        request = b'{"v": 1, "op": "get"}'
        self.error(self.key, request + b" " * (MIB + 1 - len(request)), "too_large")

    def test_payload_of_exactly_1_mib_is_accepted(self):
        request = b'{"v": 1, "op": "get"}'
        body = request + b" " * (MIB - len(request))
        self.assertEqual(len(body), MIB)
        self.ok(self.key, body)

    def test_unknown_op_is_unknown_op(self):
        self.error(self.key, {"v": 1, "op": "explode"}, "unknown_op")

    def test_size_is_checked_before_json(self):
        self.error(self.key, b"\xff" * (MIB + 1), "too_large")

    def test_json_is_checked_before_v(self):
        self.error(self.key, b'{"v": 2, "op": "explode", ', "bad_json")

    def test_v_is_checked_before_op(self):
        self.error(self.key, {"v": 2, "op": "explode"}, "unsupported_version")
        self.error(self.key, {"v": "1", "op": "explode"}, "bad_request")

    def test_op_is_checked_before_fields(self):
        self.error(self.key, {"v": 1, "op": "explode", "state": 3}, "unknown_op")
        self.error(self.key, {"v": 2, "op": "replace"}, "unsupported_version")

    def test_fields_are_checked_before_the_service_decides(self):
        # A sensor refuses every replace, but a replace without `state` is not a request at all.
        self.error(self.key, {"v": 1, "op": "replace"}, "bad_request")

    def test_error_reply_is_an_ordinary_zenoh_reply(self):
        for payload in (b"not json", {"v": 2, "op": "get"}, {"v": 1, "op": "explode"}, b" " * (MIB + 1)):
            with self.subTest(payload=encode(payload)[:20]):
                rs = self.replies(self.key, payload)
                self.assertEqual(len(rs), 1)
                self.assertIsNone(rs[0].err)
                self.assertIsNotNone(rs[0].ok)

    def test_error_envelope_is_v_and_error_with_code_and_non_empty_message(self):
        for payload in (b"not json", {"v": 2, "op": "get"}, {"v": 1, "op": "explode"}, {"op": "get"},
                        {"v": 1, "op": "replace", "state": [1, 2, 3]}):
            with self.subTest(payload=encode(payload)[:40]):
                rs = self.replies(self.key, payload)
                body = json.loads(rs[0].ok.payload.to_bytes())
                self.assertEqual(set(body), {"v", "error"}, body)
                self.assertEqual(body["v"], 1)
                self.assertLessEqual({"code", "message"}, set(body["error"]), body)
                self.assertTrue(body["error"]["message"].strip(), body)

    def test_ok_envelope_is_v_and_ok(self):
        rs = self.replies(self.key, {"v": 1, "op": "get"})
        body = json.loads(rs[0].ok.payload.to_bytes())
        self.assertEqual(set(body), {"v", "ok"}, body)
        self.assertEqual(body["v"], 1)

    def test_service_keeps_serving_after_bad_requests(self):
        bad = [b"not json", b"", {"v": 2, "op": "get"}, {"op": "get"}, {"v": 1, "op": "explode"},
               b" " * (MIB + 1), {"v": 1, "op": "replace", "state": 1}, [], b"\xff"]
        for payload in bad * 3:
            rs = self.replies(self.key, payload)
            self.assertEqual(len(rs), 1)
            self.assertIn("error", self.check_reply(rs[0], self.key))
        self.assertEqual(self.get(self.key)["type"], {"kind": "position"})
        self.assertTrue(self.is_live(self.key))

    def test_malformed_traceparent_attachment_is_ignored(self):
        for attachment in (b"garbage", b"00-zz-00-01", b"\xff\xfe"):
            with self.subTest(attachment=attachment):
                body = self.request(self.key, {"v": 1, "op": "get"}, attachment=attachment)
                self.assertIn("ok", body, body)

    def test_traceparent_attachment_is_accepted(self):
        body = self.request(self.key, {"v": 1, "op": "get"},
                            attachment=b"00-4bf92f3577b34da6a3ce929d0e0e4736-00f067aa0ba902b7-01")
        self.assertIn("ok", body, body)

    def test_reads_may_run_concurrently(self):
        payloads = [{"v": 1, "op": "get"}, {"v": 1, "op": "subscribe"}, {"v": 1, "op": "lookup"}] * 5
        handlers = [self.session.get(self.key, payload=encode(p), timeout=TIMEOUT) for p in payloads]
        for p, handler in zip(payloads, handlers):
            rs = list(handler)
            self.assertEqual(len(rs), 1, p)
            self.assertIn("ok", self.check_reply(rs[0], self.key), p)


# ==============================================================================================
# Frames and commands
# ==============================================================================================


class Frames(Sim):
    @property
    def robot(self):
        return self.uri("robot", "dexter")

    def frames(self, count):
        """`count` frames from the robot's frame key, decoded."""
        return self.collect(self.robot + "/@frame", count)

    def names(self, kind):
        return {e["uri"]["name"] for e in self.directory() if e["uri"]["kind"] == kind}

    def put(self, key, payload):
        self.session.put(key, encode(payload))

    def command_key(self, effector):
        return self.uri("effector", effector) + "/@command"

    def test_robot_is_a_service_with_contract_cb_robot(self):
        entry = self.entry("robot", "dexter")
        self.assertIsNotNone(entry, "the robot is in the directory")
        self.assertEqual(entry["contract"], {"name": "cb.robot", "version": 1})
        self.assertEqual(entry["type"], "robot")
        self.assertTrue(self.is_live(self.robot))

    def test_robot_state_names_its_frame_key_and_resources_by_role(self):
        s = self.get(self.robot)
        self.assertEqual(s["frame"], self.robot + "/@frame")
        self.assertEqual(s["packed"], self.robot + "/@frame/packed")
        self.assertIsInstance(s["frames"], int)
        self.assertTrue(is_number(s["time"]))
        self.assertEqual(set(s["sensors"]), self.names("sensor"))
        self.assertEqual(set(s["references"]), self.names("reference"))
        self.assertEqual(set(s["effectors"]), self.names("effector"))

    def test_robot_planning_grids_cover_its_hands_and_add_up(self):
        planning = self.get(self.robot)["planning"]
        self.assertEqual(len(planning), 1, "both hands share one grid")
        grid = planning[0]
        self.assertEqual(
            set(grid),
            {"sensors", "origin", "cell", "dims", "margin", "goal_within", "runs"},
            grid.keys(),
        )
        self.assertEqual(set(grid["sensors"]), {"right_hand.position", "left_hand.position"})
        nx, ny, nz = grid["dims"]
        self.assertEqual(sum(grid["runs"]), nx * ny * nz)
        self.assertTrue(all(isinstance(r, int) and r >= 0 for r in grid["runs"]))
        self.assertGreater(sum(grid["runs"][1::2]), 0, "the table occupies cells")
        # The right hand's home is in a free cell.
        hand = self.get(self.uri("sensor", "right_hand.position"))["value"]
        i, j, k = (int((hand[a] - grid["origin"][a]) // grid["cell"]) for a in range(3))
        index = i + nx * (j + ny * k)
        seen, occupied = 0, False
        for r in grid["runs"]:
            if index < seen + r:
                break
            seen += r
            occupied = not occupied
        self.assertFalse(occupied, "the hand's cell is free")

    def test_robot_refuses_replace_and_drop(self):
        self.error(self.robot, {"v": 1, "op": "replace", "state": {}}, "invalid_state")
        self.error(self.robot, {"v": 1, "op": "drop"}, "forbidden")
        self.assertTrue(self.is_live(self.robot))

    def test_robot_update_moves_a_body_and_refuses_bad_moves(self):
        def move(patch):
            return {"v": 1, "op": "update", "patch": patch}
        bodies = {b["name"]: b for b in self.get(self.robot)["scene"]["bodies"]}
        block = bodies["blue_block"]["centre"]
        # Where it is: a move the robot takes, and nothing else in the suite sees change.
        self.ok(self.robot, move({"move": {"body": "blue_block", "position": block}}))
        message = self.error(self.robot, move({"move": {"body": "unicorn", "position": [0.6, 0, 0.8]}}),
                             "invalid_state")
        self.assertIn("unicorn", message)
        self.assertIn("blue_block", message, "the refusal lists the bodies there are")
        for bad in [{"move": {"body": "post", "position": [0.6, 0.0]}},
                    {"move": {"body": "post"}},
                    {"move": {"body": "post", "position": ["a", 0, 0]}},
                    {"teleport": {}}, "post", None]:
            self.error(self.robot, move(bad), "invalid_state")
        after = {b["name"]: b for b in self.get(self.robot)["scene"]["bodies"]}
        self.assertEqual(after["post"], bodies["post"], "a refused move changes nothing")
        self.assertTrue(self.is_live(self.robot))

    def test_robot_update_moves_an_obstacle_and_its_grids_follow(self):
        post = {b["name"]: b for b in self.get(self.robot)["scene"]["bodies"]}["post"]["centre"]

        def revision():
            return self.get(self.robot).get("planning_revision", 0)

        def moved_to(position):
            before = revision()
            self.ok(self.robot, {"v": 1, "op": "update",
                                 "patch": {"move": {"body": "post", "position": position}}})
            deadline = time.monotonic() + 10
            while revision() <= before:
                self.assertLess(time.monotonic(), deadline, "the grids follow the post within 10 s")
                time.sleep(0.05)
            return revision()

        try:
            moved = moved_to([0.62, -0.3, 0.9])
            bodies = {b["name"]: b for b in self.get(self.robot)["scene"]["bodies"]}
            self.assertAlmostEqual(bodies["post"]["centre"][1], -0.3, places=9)
            # Frames carry the new revision.
            frame = self.frames(1)[0]["state"]
            self.assertGreaterEqual(frame.get("planning_revision", 0), moved)
        finally:
            # Back where it was, for the rest of the suite.
            moved_to(post)

    def test_frames_are_envelopes_with_seq_rising_by_one_per_frame(self):
        frames = self.frames(20)
        for f in frames:
            self.assertEqual(set(f), {"v", "seq", "state"}, f.keys())
            self.assertEqual(f["v"], 1)
        seqs = [f["seq"] for f in frames]
        self.assertEqual(seqs, sorted(seqs), "in order")
        self.assertEqual(len(set(seqs)), len(seqs), "no frame twice")
        self.assertGreaterEqual(self.get(self.robot)["frames"], seqs[-1])

    def test_frame_time_is_the_robots_clock_and_advances(self):
        frames = self.frames(5)
        times = [f["state"]["time"] for f in frames]
        self.assertTrue(all(b > a for a, b in zip(times, times[1:])), times)
        self.assertGreaterEqual(self.get(self.uri("sensor", "head.joints"))["time"], times[-1])

    def test_frame_holds_every_sensor_and_reference_in_the_sensor_state_shape(self):
        state = self.frames(1)[0]["state"]
        # `planning_revision` is there once the robot's planning grids have changed.
        self.assertLessEqual({"time", "sensors", "effectors"}, set(state))
        self.assertLessEqual(set(state), {"time", "sensors", "effectors", "planning_revision"})
        if "planning_revision" in state:
            self.assertIsInstance(state["planning_revision"], int)
            self.assertGreater(state["planning_revision"], 0)
        self.assertEqual(set(state["sensors"]), self.names("sensor") | self.names("reference"))
        for name, s in state["sensors"].items():
            with self.subTest(sensor=name):
                self.assertEqual(set(s), {"type", "value", "time", "maps", "jacobians"})
                self.assertEqual(s["time"], state["time"])
                if s["value"] is not None:
                    dim = type_dimension(s["type"])
                    if dim is not None:
                        self.assertEqual(len(s["value"]), dim)
                for j in s["jacobians"]:
                    self.assertIn(j["effector"], s["maps"])
                    m = j["jacobian"]
                    self.assertEqual(len(m["data"]), m["rows"] * m["cols"])

    def test_frame_holds_every_effector_in_the_effector_state_shape(self):
        state = self.frames(1)[0]["state"]
        self.assertEqual(set(state["effectors"]), self.names("effector"))
        for name, e in state["effectors"].items():
            with self.subTest(effector=name):
                self.assertLessEqual({"type", "position", "ranges", "target", "holding", "watchdog", "time"}, set(e))
                self.assertEqual(len(e["position"]), e["type"]["dof"])

    def test_a_packed_frame_holds_what_the_json_frame_of_the_same_seq_holds(self):
        # Both forms at once: the robot encodes each while someone subscribes to it.
        packed = queue.Queue()
        sub = self.session.declare_subscriber(self.robot + "/@frame/packed",
                                              lambda s: packed.put(read_frames.unpack(s.payload.to_bytes())))
        try:
            by_seq = {}
            deadline = time.monotonic() + TIMEOUT
            while True:
                self.assertLess(time.monotonic(), deadline, "no packed frame matched a JSON frame")
                for f in self.frames(5):
                    by_seq[f["seq"]] = f
                while not packed.empty():
                    p = packed.get()
                    if p["seq"] in by_seq:
                        self.assertEqual(p, by_seq[p["seq"]])
                        return
        finally:
            sub.undeclare()

    def test_command_put_sets_the_target(self):
        command = [0.3, 0.2]

        def put_and_read():
            self.put(self.command_key("head"), {"v": 1, "seq": 1, "state": {"command": command}})
            return self.get(self.uri("effector", "head"))

        self.poll(put_and_read, lambda s: s["target"] == command, "the head takes a put command")

    def test_command_put_may_leave_out_seq(self):
        command = [-0.3, 0.1]

        def put_and_read():
            self.put(self.command_key("head"), {"v": 1.0, "state": {"command": command}})
            return self.get(self.uri("effector", "head"))

        self.poll(put_and_read, lambda s: s["target"] == command, "the head takes a command without seq")

    def test_frames_show_a_put_command(self):
        command = [0.25, -0.15]
        key = self.robot + "/@frame"
        got = queue.Queue()
        sub = self.session.declare_subscriber(key, lambda s: got.put(json.loads(s.payload.to_bytes())))
        try:
            deadline = time.monotonic() + TIMEOUT
            while True:
                self.put(self.command_key("head"), {"v": 1, "state": {"command": command}})
                try:
                    f = got.get(timeout=0.1)
                except queue.Empty:
                    continue
                if f["state"]["effectors"]["head"]["target"] == command:
                    break
                self.assertLess(time.monotonic(), deadline, "no frame showed the command")
        finally:
            sub.undeclare()

    def test_bad_command_puts_are_ignored_and_the_effector_keeps_its_target(self):
        good = [0.1, 0.05]
        self.poll(lambda: (self.put(self.command_key("head"), {"v": 1, "state": {"command": good}}),
                           self.get(self.uri("effector", "head")))[1],
                  lambda s: s["target"] == good, "the good command")
        bad = [
            b"not json",
            b"\xff\xfe",
            {"v": 2, "state": {"command": [0.5, 0.5]}},
            {"state": {"command": [0.5, 0.5]}},
            {"v": 1, "state": {"command": [0.5, 0.5, 0.5]}},
            {"v": 1, "state": {"command": [0.5]}},
            {"v": 1, "state": {"command": "up"}},
            {"v": 1, "state": {"command": [0.5, 0.5], "gain": 2}},
            {"v": 1, "state": {"command": [0.5, 0.5]}, "extra": 1},
            b'{"v": 1, "state": {"command": [NaN, 0.5]}}',
            b'{"v": 1, "state": {"command": [1e400, 0.5]}}',
            b" " * (MIB + 1),
        ]
        for payload in bad:
            self.put(self.command_key("head"), payload)
        time.sleep(0.3)
        # The target is the good command's (or, once the watchdog holds, the position): never
        # anything the refused puts carried.
        self.assertNotIn(0.5, self.get(self.uri("effector", "head"))["target"])
        self.assertIsNone(self.sim.poll(), "the simulator is still running")
        again = [-0.1, 0.0]
        self.poll(lambda: (self.put(self.command_key("head"), {"v": 1, "state": {"command": again}}),
                           self.get(self.uri("effector", "head")))[1],
                  lambda s: s["target"] == again, "a good command after the bad ones")

    def test_a_law_of_the_robots_resources_cycles_once_per_frame(self):
        law = f"joint_centring({self.res('head.joints')}, {self.res('head')})"
        self.running_law("perframe", law)

        def cycle():
            return self.get(self.uri("law", "perframe"))["cycle"]

        def frame():
            return self.get(self.robot)["frames"]

        # The law's count is read inside the robot's (frames first at the start, last at the
        # end): at some 900 frames a second, the time between two reads is a frame or two.
        f0 = frame()
        c0 = cycle()
        time.sleep(1.0)
        c1 = cycle()
        f1 = frame()
        cycles, frames = c1 - c0, f1 - f0
        self.assertGreater(frames, 0)
        # No more cycles than frames; fewer only when the law was too slow for some (it then
        # skips to the latest frame).
        self.assertLessEqual(cycles, frames + 1, (cycles, frames))
        self.assertGreater(cycles, frames // 2, (cycles, frames))

    def test_read_frames_example_runs(self):
        out = subprocess.run(
            [sys.executable, "examples/python/read_frames.py", "--connect", self.endpoint, "--node", self.node,
             "--frames", "3"],
            capture_output=True, text=True, timeout=60)
        self.assertEqual(out.returncode, 0, out.stderr)
        self.assertIn(f"{self.robot}/@frame", out.stdout)
        self.assertEqual(out.stdout.count("\nframe "), 3, out.stdout)

    def test_read_frames_example_reads_packed_frames(self):
        out = subprocess.run(
            [sys.executable, "examples/python/read_frames.py", "--connect", self.endpoint, "--node", self.node,
             "--frames", "3", "--packed"],
            capture_output=True, text=True, timeout=60)
        self.assertEqual(out.returncode, 0, out.stderr)
        self.assertIn(f"{self.robot}/@frame/packed", out.stdout)
        self.assertEqual(out.stdout.count("\nframe "), 3, out.stdout)


# ==============================================================================================
# Sensors and the robot's own references
# ==============================================================================================


class Sensors(Sim):
    def sensors(self):
        return [e["uri"]["name"] for e in self.directory() if e["uri"]["kind"] == "sensor"]

    def effector_dofs(self):
        return {e["uri"]["name"]: len(self.get(self.uri("effector", e["uri"]["name"]))["position"])
                for e in self.directory() if e["uri"]["kind"] == "effector"}

    def test_sensor_state_has_type_value_time_maps_and_jacobians(self):
        names = self.sensors()
        self.assertGreater(len(names), 0)
        for name in names:
            with self.subTest(sensor=name):
                state = self.get(self.uri("sensor", name))
                self.assertLessEqual({"type", "value", "time", "maps", "jacobians"}, set(state), state)
                self.assertIsInstance(state["type"], dict)
                self.assertIsInstance(state["type"].get("kind"), str)
                self.assertTrue(state["value"] is None or all(is_number(x) for x in state["value"]), state)
                self.assertTrue(is_number(state["time"]), state)
                self.assertIsInstance(state["maps"], list)
                self.assertIsInstance(state["jacobians"], list)

    def test_sensor_value_has_the_dimension_of_its_type(self):
        for name in self.sensors():
            state = self.get(self.uri("sensor", name))
            n = type_dimension(state["type"])
            if state["value"] is not None and n is not None:
                self.assertEqual(len(state["value"]), n, (name, state))

    def test_jacobians_are_row_major_with_rows_times_cols_data(self):
        dofs = self.effector_dofs()
        seen = 0
        for name in self.sensors():
            state = self.get(self.uri("sensor", name))
            for block in state["jacobians"]:
                seen += 1
                j = block["jacobian"]
                self.assertIsInstance(j["rows"], int)
                self.assertIsInstance(j["cols"], int)
                self.assertEqual(len(j["data"]), j["rows"] * j["cols"], (name, block))
                self.assertTrue(all(is_number(x) for x in j["data"]), (name, block))
                self.assertEqual(j["cols"], dofs[block["effector"]], (name, block))
                if state["value"] is not None:
                    self.assertEqual(j["rows"], len(state["value"]), (name, block))
        self.assertGreater(seen, 0, "some sensor has a Jacobian")

    def test_jacobians_are_for_effectors_the_sensor_maps(self):
        dofs = self.effector_dofs()
        for name in self.sensors():
            state = self.get(self.uri("sensor", name))
            for effector in state["maps"]:
                self.assertIn(effector, dofs, f"{name} maps an effector of the same node")
            for block in state["jacobians"]:
                self.assertIn(block["effector"], state["maps"], (name, state))

    def test_sensor_with_a_value_gives_a_jacobian_for_each_effector_it_maps(self):
        state = self.get(self.uri("sensor", "right_hand.position"))
        self.assertIsNotNone(state["value"])
        self.assertEqual(state["maps"], ["right_arm"])
        self.assertEqual([b["effector"] for b in state["jacobians"]], state["maps"])
        j = state["jacobians"][0]["jacobian"]
        self.assertEqual((j["rows"], j["cols"]), (3, 7))

    def test_sensor_time_is_the_robots_clock_and_advances(self):
        key = self.uri("sensor", "head.joints")
        t0 = self.get(key)["time"]
        self.poll(lambda: self.get(key)["time"], lambda t: t > t0, "the robot's clock advances")

    def test_sensor_refuses_replace_with_invalid_state(self):
        key = self.uri("sensor", "head.joints")
        before = self.get(key)
        self.error(key, {"v": 1, "op": "replace", "state": {**before, "value": [0.7, 0.7]}}, "invalid_state")
        self.error(key, {"v": 1, "op": "replace", "state": [0.7, 0.7]}, "invalid_state")
        after = self.get(key)
        self.assertEqual(after["type"], before["type"])
        self.assertNotEqual(after["value"], [0.7, 0.7])

    def test_sensor_refuses_update_with_invalid_state(self):
        key = self.uri("sensor", "head.joints")
        self.error(key, {"v": 1, "op": "update", "patch": {"value": [0.7, 0.7]}}, "invalid_state")
        self.error(key, {"v": 1, "op": "update", "patch": {}}, "invalid_state")
        self.assertNotEqual(self.get(key)["value"], [0.7, 0.7])

    def test_robot_reference_has_the_sensor_state_shape(self):
        state = self.get(self.uri("reference", "stereo.red"))
        self.assertLessEqual({"type", "value", "time", "maps", "jacobians"}, set(state), state)
        self.assertEqual(state["type"], {"kind": "position"})
        self.assertTrue(state["value"] is None or len(state["value"]) == 3, state)
        self.assertTrue(state["time"] is None or is_number(state["time"]), state)

    def test_robot_reference_is_read_only(self):
        key = self.uri("reference", "stereo.red")
        self.error(key, {"v": 1, "op": "update", "patch": {"value": [1.0, 2.0, 3.0]}}, "invalid_state")
        self.error(key, {"v": 1, "op": "replace", "state": {"value": [1.0, 2.0, 3.0]}}, "invalid_state")
        self.assertNotEqual(self.get(key)["value"], [1.0, 2.0, 3.0])


# ==============================================================================================
# Effectors
# ==============================================================================================


class Effectors(Sim):
    def test_effector_state_has_the_documented_fields(self):
        names = [e["uri"]["name"] for e in self.directory() if e["uri"]["kind"] == "effector"]
        self.assertIn("head", names)
        for name in names:
            with self.subTest(effector=name):
                s = self.get(self.uri("effector", name))
                self.assertLessEqual({"type", "position", "ranges", "target", "holding", "watchdog", "time"}, set(s))
                self.assertEqual(s["type"]["kind"], "configuration", s)
                dof = s["type"]["dof"]
                self.assertIsInstance(s["type"]["chain"], str)
                self.assertEqual(len(s["position"]), dof, s)
                self.assertEqual(len(s["target"]), dof, s)
                self.assertEqual(len(s["ranges"]), dof, s)
                for r in s["ranges"]:
                    self.assertTrue(r["lower"] is None or is_number(r["lower"]), r)
                    self.assertTrue(r["upper"] is None or is_number(r["upper"]), r)
                    if r["lower"] is not None and r["upper"] is not None:
                        self.assertLessEqual(r["lower"], r["upper"], r)
                self.assertIsInstance(s["holding"], bool)
                self.assertTrue(is_number(s["watchdog"]) and s["watchdog"] > 0, s)
                self.assertTrue(is_number(s["time"]), s)

    def test_head_is_the_documented_pan_tilt_effector(self):
        s = self.get(self.uri("effector", "head"))
        self.assertEqual(s["type"], {"kind": "configuration", "chain": "pan_tilt", "dof": 2})
        self.assertEqual(s["ranges"], [{"lower": -2.5, "upper": 2.5}, {"lower": -0.6, "upper": 1.3}])

    def test_command_of_the_right_dimension_sets_the_target(self):
        key = self.uri("effector", "left_arm")
        command = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7]
        body = self.update(key, {"command": command})
        self.assertIn("ok", body, body)
        self.assertEqual(body["ok"]["target"], command)
        self.assertFalse(body["ok"]["holding"], "a commanded effector is not holding")

    def test_replace_with_a_command_sets_the_target(self):
        key = self.uri("effector", "left_arm")
        command = [0.2, 0.1, 0.0, -0.1, 0.0, 0.1, 0.2]
        body = self.replace(key, {"command": command})
        self.assertIn("ok", body, body)
        self.assertEqual(body["ok"]["target"], command)

    def test_effector_moves_to_its_target(self):
        key = self.uri("effector", "head")
        command = [0.4, 0.3]

        def commanded():
            self.ok(key, {"v": 1, "op": "update", "patch": {"command": command}})
            return self.get(key)

        self.poll(commanded, lambda s: all(abs(p - c) < 0.01 for p, c in zip(s["position"], command)),
                  "the head reaches its commanded position")

    def test_accepted_command_is_notified_with_seq_up_by_one(self):
        key = self.uri("effector", "right_hand")
        got = queue.Queue()
        sub = self.session.declare_subscriber(key + "/@state", lambda s: got.put(json.loads(s.payload.to_bytes())))
        try:
            self.first_notification(key, {"command": [0.0, 0.0, 0.0]}, got)
            self.drain(got)
            commands = [[0.1 * i, 0.2, 0.3] for i in range(1, 6)]
            for c in commands:
                self.assertIn("ok", self.update(key, {"command": c}))
            notes = [got.get(timeout=TIMEOUT) for _ in commands]
        finally:
            sub.undeclare()
        self.assertEqual([n["state"]["target"] for n in notes], commands)
        seqs = [n["seq"] for n in notes]
        self.assertEqual(seqs, list(range(seqs[0], seqs[0] + len(seqs))), seqs)

    def test_command_is_clamped_to_ranges(self):
        key = self.uri("effector", "left_hand")
        s = self.get(key)
        body = self.update(key, {"command": [100.0, -100.0, 1e308]})
        self.assertIn("ok", body, body)
        r = s["ranges"]
        self.assertEqual(body["ok"]["target"], [r[0]["upper"], r[1]["lower"], r[2]["upper"]])

    def test_command_of_the_wrong_dimension_is_invalid_state(self):
        key = self.uri("effector", "head")
        for command in ([0.1], [0.1, 0.2, 0.3], []):
            with self.subTest(command=command):
                self.error(key, {"v": 1, "op": "update", "patch": {"command": command}}, "invalid_state")
        self.assertEqual(len(self.get(key)["target"]), 2)

    def test_command_of_the_wrong_shape_is_invalid_state(self):
        key = self.uri("effector", "head")
        for command in ("fast", [0.1, "a"], [[0.1], [0.2]], {"pan": 0.1}, 3, [True, False]):
            with self.subTest(command=command):
                self.error(key, {"v": 1, "op": "update", "patch": {"command": command}}, "invalid_state")

    def test_unknown_fields_are_invalid_state(self):
        key = self.uri("effector", "head")
        for patch in ({"bogus": 1}, {"command": [0.0, 0.0], "bogus": 1}, {"target": [0.0, 0.0]},
                      {"position": [0.0, 0.0]}):
            with self.subTest(patch=patch):
                self.error(key, {"v": 1, "op": "update", "patch": patch}, "invalid_state")

    def test_refused_command_leaves_the_old_target(self):
        key = self.uri("effector", "right_hand")
        self.ok(key, {"v": 1, "op": "update", "patch": {"command": [0.5, 0.6, 0.7]}})
        self.error(key, {"v": 1, "op": "update", "patch": {"command": [0.1]}}, "invalid_state")
        s = self.get(key)
        # Either still the commanded target or, if the watchdog fired meanwhile, the held position.
        self.assertTrue(s["target"] == [0.5, 0.6, 0.7] or (s["holding"] and s["target"] == s["position"]), s)

    def _command_and_watch(self, key, command):
        """Command once, then read until holding; returns (the command's reply state, every read)."""
        first = self.ok(key, {"v": 1, "op": "update", "patch": {"command": command}})
        reads = []

        def read():
            s = self.get(key)
            reads.append(s)
            return s

        self.poll(read, lambda s: s["holding"], "the effector holds after its watchdog", interval=0.005)
        return first, reads

    def test_effector_holds_after_its_watchdog_without_a_command(self):
        first, reads = self._command_and_watch(self.uri("effector", "left_hand"), [0.8, 0.4, 1.2])
        self.assertFalse(first["holding"])
        held = reads[-1]
        self.assertTrue(held["holding"])
        self.assertGreaterEqual(held["time"], first["time"] + first["watchdog"] * 0.9, (first, held))

    def test_effector_does_not_hold_before_its_watchdog(self):
        first, reads = self._command_and_watch(self.uri("effector", "left_hand"), [0.2, 1.0, 0.6])
        early = [s for s in reads if s["time"] < first["time"] + first["watchdog"] * 0.9]
        self.assertTrue(all(not s["holding"] for s in early), [(s["time"], s["holding"]) for s in early])

    def test_holding_effector_target_is_its_position(self):
        key = self.uri("effector", "head")
        _, reads = self._command_and_watch(key, [-1.0, 0.9])
        held = reads[-1]
        self.assertEqual(held["target"], held["position"], held)
        later = self.get(key)
        self.assertTrue(later["holding"])
        self.assertEqual(later["target"], later["position"], later)

    def test_holding_effector_stays_where_it_is(self):
        key = self.uri("effector", "head")
        _, reads = self._command_and_watch(key, [1.5, -0.3])
        held = reads[-1]
        time.sleep(0.3)  # three seconds of robot time
        later = self.get(key)
        self.assertTrue(later["holding"])
        for a, b in zip(held["position"], later["position"]):
            self.assertAlmostEqual(a, b, places=3)


# ==============================================================================================
# Potentials
# ==============================================================================================


class Potentials(Sim):
    NAMES = ("hooke", "manipulability", "joint_centring", "harmonic")

    def test_one_service_per_potential(self):
        tokens = self.tokens()
        entries = {e["uri"]["name"]: e for e in self.directory() if e["uri"]["kind"] == "potential"}
        for name in self.NAMES:
            self.assertIn(f"cb/@live/{self.node}/potential/{name}", tokens)
            self.assertIn(name, entries)
            self.assertEqual(entries[name]["contract"], {"name": "cb.potential", "version": 1})

    def test_potential_state_has_the_documented_fields(self):
        for name in self.NAMES:
            with self.subTest(potential=name):
                s = self.get(self.uri("potential", name))
                self.assertEqual(s["potential"], name)
                self.assertIsInstance(s["accepts"], str)
                self.assertIsInstance(s["needs_reference"], bool)
                self.assertIsInstance(s["description"], str)

    def test_hookes_law_needs_a_reference(self):
        self.assertIs(self.get(self.uri("potential", "hooke"))["needs_reference"], True)
        self.assertIs(self.get(self.uri("potential", "joint_centring"))["needs_reference"], False)

    def test_the_harmonic_potential_may_take_a_goal(self):
        harmonic = self.get(self.uri("potential", "harmonic"))
        self.assertIs(harmonic["needs_reference"], False)
        self.assertIs(harmonic["takes_reference"], True)
        self.assertIs(self.get(self.uri("potential", "hooke"))["takes_reference"], True)
        self.assertIs(self.get(self.uri("potential", "joint_centring"))["takes_reference"], False)


# ==============================================================================================
# Drop
# ==============================================================================================


class Drop(Sim):
    def assert_refuses_drop(self, key):
        self.error(key, {"v": 1, "op": "drop"}, "forbidden")
        self.assertIn("ok", self.request(key, {"v": 1, "op": "get"}), "it keeps serving")
        self.assertTrue(self.is_live(key), "it stays live")
        e = self.entry(key.split("/")[2], key.split("/")[3])
        self.assertEqual(e["status"], "running", e)

    def test_sensor_refuses_drop_with_forbidden(self):
        self.assert_refuses_drop(self.uri("sensor", "head.joints"))

    def test_effector_refuses_drop_with_forbidden(self):
        self.assert_refuses_drop(self.uri("effector", "head"))

    def test_robot_reference_refuses_drop_with_forbidden(self):
        self.assert_refuses_drop(self.uri("reference", "stereo.red"))

    def test_potential_refuses_drop_with_forbidden(self):
        self.assert_refuses_drop(self.uri("potential", "hooke"))

    def test_law_manager_refuses_drop_with_forbidden(self):
        self.assert_refuses_drop(self.manager)

    def test_controller_refuses_drop_with_forbidden(self):
        self.running_law("ctl", f"joint_centring({self.res('left_arm.joints')}, {self.res('left_arm')})")
        key = self.uri("controller", "ctl.0")
        self.poll(lambda: self.is_live(key), bool, "the controller service is live")
        self.assert_refuses_drop(key)
        self.assertIn(self.get(self.uri("law", "ctl"))["phase"], ("running", "quiescent"))

    def _dropped_law(self, name, effector="right_arm"):
        law = f"joint_centring({self.res(effector + '.joints')}, {self.res(effector)})"
        self.running_law(name, law)
        key = self.uri("law", name)
        self.poll(lambda: self.is_live(key), bool, "the law is live")
        return key, self.drop(key)

    def test_law_drop_replies_null(self):
        _, body = self._dropped_law("dnull")
        self.assertEqual(body, {"v": 1, "ok": None})

    def test_dropped_law_loses_its_liveliness_token(self):
        key, _ = self._dropped_law("dtoken")
        self.poll(lambda: self.is_live(key), lambda live: not live, "the dropped law's token goes")

    def test_dropped_law_answers_dropped_or_not_at_all(self):
        key, _ = self._dropped_law("dlater")
        for _ in range(10):
            # A query that reaches the queryable while it is being withdrawn can go unanswered:
            # the client's own timeout (Zenoh's "Timeout" error reply) is no answer at all.
            rs = [r for r in self.replies(key, {"v": 1, "op": "get"})
                  if not (r.err is not None and r.err.payload.to_bytes() == b"Timeout")]
            self.assertLessEqual(len(rs), 1)
            if rs:
                body = self.check_reply(rs[0], key)
                self.assertEqual(body.get("error", {}).get("code"), "dropped", body)
            time.sleep(0.05)

    def test_dropped_law_is_dropped_in_the_directory_or_gone(self):
        self._dropped_law("ddir")
        for _ in range(5):
            e = self.entry("law", "ddir")
            self.assertTrue(e is None or e["status"] == "dropped", e)
            time.sleep(0.05)

    def test_dropped_law_stays_listed_as_stopped(self):
        self._dropped_law("dlisted")
        m = self.poll(lambda: self.get(self.manager), lambda m: m["laws"].get("dlisted", {}).get("phase") == "stopped",
                      "the manager lists the dropped law as stopped")
        for _ in range(5):
            time.sleep(0.1)
            m = self.get(self.manager)
            self.assertEqual(m["laws"]["dlisted"]["phase"], "stopped", m)

    def test_dropped_law_effectors_hold(self):
        eff = self.uri("effector", "left_hand")
        self.running_law("dhold", f"joint_centring({self.res('left_hand.joints')}, {self.res('left_hand')})")
        self.poll(lambda: self.get(eff), lambda s: not s["holding"], "the running law commands its effector")
        self.assertEqual(self.drop(self.uri("law", "dhold")), {"v": 1, "ok": None})
        self.poll(lambda: self.get(eff), lambda s: s["holding"], "the dropped law's effector holds")

    def test_drop_runs_after_the_requests_before_it(self):
        body = self.update(self.manager, {"reference": {"name": "ordered", "type": {"kind": "position"},
                                                        "value": [0.0, 0.0, 0.0]}})
        self.assertIn("ok", body, body)
        self.addCleanup(lambda: self.replies(self.manager, {"v": 1, "op": "update",
                                                            "patch": {"remove_reference": "ordered"}}))
        key = self.uri("reference", "ordered")
        self.poll(lambda: self.is_live(key), bool, "the reference is served")
        payloads = [{"v": 1, "op": "update", "patch": {"value": [0.1, 0.2, 0.3]}},
                    {"v": 1, "op": "update", "patch": {"value": [0.4, 0.5, 0.6]}},
                    {"v": 1, "op": "drop"},
                    {"v": 1, "op": "update", "patch": {"value": [0.7, 0.8, 0.9]}}]
        handlers = [self.session.get(key, payload=encode(p), timeout=TIMEOUT) for p in payloads]
        answers = [[self.check_reply(r, key) for r in h] for h in handlers]
        self.assertEqual([a[0].get("ok", {}).get("value") for a in answers[:2]],
                         [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]], answers)
        self.assertEqual(answers[2], [{"v": 1, "ok": None}], answers)
        self.assertTrue(answers[3] == [] or answers[3][0].get("error", {}).get("code") == "dropped", answers)

    def test_dropped_law_controllers_are_withdrawn(self):
        self.running_law("dctl", f"joint_centring({self.res('head.joints')}, {self.res('head')})")
        ctl = self.uri("controller", "dctl.0")
        self.poll(lambda: self.is_live(ctl), bool, "the controller is live")
        self.drop(self.uri("law", "dctl"))
        self.poll(lambda: self.is_live(ctl), lambda live: not live, "the controller's token goes with its law")


# ==============================================================================================
# Laws and the law manager
# ==============================================================================================


class Laws(Sim):
    def centring(self, effector="head"):
        return f"joint_centring({self.res(effector + '.joints')}, {self.res(effector)})"

    def test_start_with_text_serves_the_law(self):
        self.start_law("txt", self.centring())
        key = self.uri("law", "txt")
        self.poll(lambda: self.is_live(key), bool, "the law's token appears")
        status = self.law_status("txt", lambda s: True, "the law answers")
        self.assertEqual(status["text"], self.centring())
        e = self.entry("law", "txt")
        self.assertEqual(e["contract"], {"name": "cb.law", "version": 1}, e)
        self.assertEqual(e["status"], "running", e)

    def test_start_with_json_serves_the_law(self):
        law = {"controllers": [{"potential": "joint_centring", "feedback": self.res("head.joints"),
                                "effector": self.res("head")}]}
        self.start_law("js", law)
        status = self.law_status("js", lambda s: True, "the law answers")
        c = status["law"]["controllers"]
        self.assertEqual(len(c), 1)
        self.assertEqual((c[0]["potential"], c[0]["feedback"], c[0]["effector"]),
                         ("joint_centring", self.res("head.joints"), self.res("head")))
        self.assertEqual(status["text"], self.centring())

    def test_law_status_has_the_documented_fields(self):
        status = self.running_law("shape", self.centring())
        self.assertLessEqual({"law", "text", "phase", "cycle", "time", "state", "controllers", "restarts",
                              "removed", "error"}, set(status), status)
        self.assertIsInstance(status["law"], dict)
        self.assertIsInstance(status["law"]["controllers"], list)
        self.assertIsInstance(status["text"], str)
        self.assertIn(status["phase"], PHASES)
        self.assertIsInstance(status["cycle"], int)
        self.assertTrue(is_number(status["time"]))
        self.assertIsInstance(status["state"], str)
        self.assertIsInstance(status["controllers"], list)
        self.assertIsInstance(status["restarts"], list)
        self.assertIsInstance(status["removed"], list)
        self.assertTrue(status["error"] is None or isinstance(status["error"], str))

    def test_law_controllers_have_controller_phi_phidot_predicate(self):
        status = self.running_law("ctlshape", self.centring())
        self.assertEqual(len(status["controllers"]), len(status["law"]["controllers"]))
        self.assertEqual(len(status["restarts"]), len(status["controllers"]))
        for c in status["controllers"]:
            self.assertEqual(c["controller"]["potential"], "joint_centring")
            self.assertEqual(c["controller"]["feedback"], self.res("head.joints"))
            self.assertEqual(c["controller"]["effector"], self.res("head"))
            self.assertTrue(is_number(c["phi"]), c)
            self.assertTrue(is_number(c["phidot"]), c)
            self.assertIn(c["predicate"], PREDICATE_CHARS)

    def test_law_state_has_one_predicate_character_per_controller(self):
        text = f"{self.centring('right_arm')} <| hooke({self.res('right_hand.position')}, " \
               f"{self.res('stereo.red')}, {self.res('right_arm')})"
        status = self.running_law("pred", text)
        self.assertEqual(len(status["state"]), 2, status["state"])
        self.assertLessEqual(set(status["state"]), PREDICATE_CHARS)
        self.assertEqual(status["state"], "".join(c["predicate"] for c in status["controllers"]))

    def test_subject_to_text_lists_the_superior_controller_first(self):
        text = f"{self.centring('right_arm')} <| hooke({self.res('right_hand.position')}, " \
               f"{self.res('stereo.red')}, {self.res('right_arm')})"
        status = self.running_law("subj", text)
        self.assertEqual([c["potential"] for c in status["law"]["controllers"]], ["hooke", "joint_centring"])
        self.assertEqual(status["law"]["controllers"][0]["reference"], self.res("stereo.red"))
        self.assertEqual(status["text"], text)

    def test_projection_defaults_to_task(self):
        status = self.running_law("proj", self.centring())
        self.assertEqual(status["law"].get("projection", "task"), "task")

    def test_predicate_defaults_are_epsilon_1e_5_and_release_50(self):
        status = self.running_law("eps", self.centring())
        predicates = status["law"]["settings"]["predicates"]
        self.assertEqual(predicates["epsilon"], 1e-5)
        self.assertEqual(predicates["release"], 50)

    def test_law_cycle_and_time_advance(self):
        first = self.running_law("adv", self.centring())
        later = self.law_status("adv", lambda s: s["cycle"] > first["cycle"] + 5, "the law's cycles advance")
        self.assertGreater(later["time"], first["time"])

    def test_each_controller_is_a_service_at_law_dot_priority(self):
        text = f"{self.centring('right_arm')} <| hooke({self.res('right_hand.position')}, " \
               f"{self.res('stereo.red')}, {self.res('right_arm')})"
        self.running_law("two", text)
        for priority, potential in [(0, "hooke"), (1, "joint_centring")]:
            key = self.uri("controller", f"two.{priority}")
            self.poll(lambda: self.is_live(key), bool, f"{key} is live")
            s = self.get(key)
            self.assertEqual(s["law"], self.uri("law", "two"), s)
            self.assertEqual(s["priority"], priority, s)
            self.assertEqual(s["controller"]["potential"], potential, s)
            self.assertIn(s["predicate"], PREDICATE_CHARS)
            # PROTOCOL.md shows numbers; without a stimulus (`-`) there is no phi to show.
            self.assertTrue(is_number(s["phi"]) or (s["phi"] is None and s["predicate"] == "-"), s)
            self.assertTrue(is_number(s["phidot"]), s)
            e = self.entry("controller", f"two.{priority}")
            self.assertEqual(e["contract"], {"name": "cb.controller", "version": 1}, e)

    def test_manager_lists_a_running_law_with_uri_text_phase_state_error(self):
        self.running_law("listed", self.centring())
        m = self.get(self.manager)
        self.assertLessEqual({"laws", "errors", "references"}, set(m), m)
        law = m["laws"]["listed"]
        self.assertEqual(law["uri"], self.uri("law", "listed"))
        self.assertEqual(law["text"], self.centring())
        self.assertIn(law["phase"], PHASES)
        self.assertIsInstance(law["state"], str)
        self.assertIn("error", law)
        e = self.entry("manager", "laws")
        self.assertEqual(e["contract"], {"name": "cb.law_manager", "version": 1})

    def test_start_that_does_not_parse_is_invalid_state(self):
        for law in ("spring(a/b, a/c)", "joint_centring((", "", 3):
            with self.subTest(law=law):
                self.error(self.manager, {"v": 1, "op": "update", "patch": {"start": {"name": "np", "law": law}}},
                           "invalid_state")
        self.assertNotIn("np", self.get(self.manager)["laws"])

    def test_manager_request_that_does_not_parse_is_invalid_state(self):
        for patch in ({"launch": 1}, {"start": {"name": "nolaw"}}, {"start": "x"}, {"stop": 3}, 3):
            with self.subTest(patch=patch):
                self.error(self.manager, {"v": 1, "op": "update", "patch": patch}, "invalid_state")

    def test_ill_typed_start_shows_in_the_managers_errors(self):
        law = f"hooke({self.res('right_hand.position')}, {self.res('stereo.red')}, {self.res('head')})"
        self.start_law("illtyped", law)
        m = self.poll(lambda: self.get(self.manager), lambda m: "illtyped" in m["errors"], "the error is listed")
        self.assertIsInstance(m["errors"]["illtyped"], str)
        self.assertTrue(m["errors"]["illtyped"])
        self.assertNotIn("illtyped", m["laws"])
        self.assertFalse(self.is_live(self.uri("law", "illtyped")))

    def test_start_naming_an_unknown_resource_shows_in_the_managers_errors(self):
        law = f"joint_centring({self.res('no_such.joints')}, {self.res('head')})"
        self.start_law("unknownres", law)
        m = self.poll(lambda: self.get(self.manager), lambda m: "unknownres" in m["errors"], "the error is listed")
        self.assertTrue(m["errors"]["unknownres"])

    def test_law_that_fails_after_binding_stays_listed_as_failed_with_its_error(self):
        # A hand's joints branch: it drives no chain, so its manipulability fails each cycle.
        law = f"manipulability({self.res('right_hand.joints')}, {self.res('right_hand')})"
        self.start_law("fails", law)
        m = self.poll(lambda: self.get(self.manager),
                      lambda m: m["laws"].get("fails", {}).get("phase") == "failed", "the law fails")
        self.assertNotIn("fails", m["errors"], "it bound: not a start error")
        for _ in range(10):
            entry = m["laws"]["fails"]
            self.assertEqual(entry["phase"], "failed", entry)
            self.assertIsInstance(entry["error"], str, entry)
            self.assertTrue(entry["error"], entry)
            time.sleep(0.1)
            m = self.get(self.manager)
            self.assertIn("fails", m["laws"], "it stays listed")

    def test_stop_removes_a_failed_law_from_the_list(self):
        law = f"manipulability({self.res('right_hand.joints')}, {self.res('right_hand')})"
        self.start_law("failstop", law)
        self.poll(lambda: self.get(self.manager),
                  lambda m: m["laws"].get("failstop", {}).get("phase") == "failed", "the law fails")
        self.assertIn("ok", self.update(self.manager, {"stop": "failstop"}))
        self.assertNotIn("failstop", self.get(self.manager)["laws"])

    def test_a_law_of_the_same_name_replaces_an_ended_one_in_the_list(self):
        self.start_law("again", f"manipulability({self.res('right_hand.joints')}, {self.res('right_hand')})")
        self.poll(lambda: self.get(self.manager),
                  lambda m: m["laws"].get("again", {}).get("phase") == "failed", "the law fails")
        self.start_law("again", self.centring(), wait_listed=False)
        m = self.poll(lambda: self.get(self.manager),
                      lambda m: m["laws"].get("again", {}).get("phase") in ("running", "quiescent"),
                      "the new law runs under the old name")
        self.assertEqual(m["laws"]["again"]["text"], self.centring())
        self.assertIsNone(m["laws"]["again"]["error"])

    def test_stop_removes_a_law_from_the_list_at_once(self):
        self.running_law("stopme", self.centring())
        body = self.update(self.manager, {"stop": "stopme"})
        self.assertIn("ok", body, body)
        self.assertNotIn("stopme", body["ok"]["laws"], "the stop's reply (the new state) lists it no more")
        self.assertNotIn("stopme", self.get(self.manager)["laws"], "the next get lists it no more")

    def test_stopped_law_is_withdrawn(self):
        self.running_law("withdraw", self.centring())
        key = self.uri("law", "withdraw")
        self.poll(lambda: self.is_live(key), bool, "the law is live")
        self.update(self.manager, {"stop": "withdraw"})
        self.poll(lambda: self.is_live(key), lambda live: not live, "the stopped law's token goes")
        self.poll(lambda: self.replies(key, {"v": 1, "op": "get"}), lambda rs: rs == [],
                  "the stopped law gets no reply")

    def test_replace_swaps_the_law(self):
        self.running_law("swap", self.centring())
        new = self.centring("left_arm")
        body = self.replace(self.uri("law", "swap"), {"law": new})
        self.assertIn("ok", body, body)
        self.law_status("swap", lambda s: s["text"] == new, "the new law runs")
        self.law_status("swap", lambda s: s["error"] is None, "a clean swap has no error")
        self.poll(lambda: self.get(self.manager), lambda m: m["laws"]["swap"]["text"] == new,
                  "the manager lists the swapped law's text")

    def test_status_after_a_swap_describes_one_law(self):
        self.running_law("onelaw", self.centring())
        new = self.centring("left_arm")
        self.assertIn("ok", self.replace(self.uri("law", "onelaw"), {"law": new}))
        reads = []
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            reads.append(self.get(self.uri("law", "onelaw")))
            time.sleep(0.01)
        # Right after the swap the status is `starting`, every predicate `X`, no controllers;
        # otherwise its controllers are those of its law.
        mixed = [(s["cycle"], s["text"], [c["controller"]["effector"] for c in s["controllers"]], s["phase"])
                 for s in reads
                 if not (s["phase"] == "starting" and s["controllers"] == []
                         and set(s["state"]) <= {"X"} and len(s["state"]) == len(s["law"]["controllers"]))
                 and [(c["controller"]["potential"], c["controller"]["feedback"], c["controller"]["effector"])
                      for c in s["controllers"]]
                 != [(c["potential"], c["feedback"], c["effector"]) for c in s["law"]["controllers"]]]
        self.assertEqual(mixed, [], "each status's `controllers` are those of its `law`")
        self.assertEqual(reads[-1]["text"], new)

    def test_replace_with_a_law_that_does_not_parse_is_invalid_state(self):
        self.running_law("swapbad", self.centring())
        self.error(self.uri("law", "swapbad"), {"v": 1, "op": "replace", "state": {"law": "spring(a/b, a/c)"}},
                   "invalid_state")
        self.error(self.uri("law", "swapbad"), {"v": 1, "op": "replace", "state": {"rule": 1}}, "invalid_state")
        self.assertEqual(self.get(self.uri("law", "swapbad"))["text"], self.centring())

    def _ill_typed_swap(self, name):
        self.running_law(name, self.centring())
        ill = f"hooke({self.res('right_arm.joints')}, {self.res('stereo.red')}, {self.res('right_arm')})"
        body = self.replace(self.uri("law", name), {"law": ill})
        self.assertIn("ok", body, f"an ill-typed swap parses: {body}")
        return self.law_status(name, lambda s: s["error"] is not None, "the refused swap shows in `error`")

    def test_ill_typed_swap_leaves_the_old_law_running(self):
        status = self._ill_typed_swap("keep")
        self.assertEqual(status["text"], self.centring())
        self.assertIn(status["phase"], ("running", "quiescent"))
        later = self.law_status("keep", lambda s: s["cycle"] > status["cycle"] + 5, "the old law keeps cycling")
        self.assertEqual(later["text"], self.centring())

    def test_ill_typed_swap_error_stays_until_a_later_swap_succeeds(self):
        status = self._ill_typed_swap("sticky")
        start = status["cycle"]
        deadline = time.monotonic() + 2.0  # about twenty seconds of robot time
        while time.monotonic() < deadline:
            s = self.get(self.uri("law", "sticky"))
            self.assertIsNotNone(s["error"], f"cycle {s['cycle']} (swap refused by cycle {start}): {s}")
            self.assertEqual(s["text"], self.centring())
            time.sleep(0.05)
        self.assertGreater(s["cycle"], start + 20, "many cycles passed")
        m = self.get(self.manager)
        self.assertIsNotNone(m["laws"]["sticky"]["error"], m)
        new = self.centring("left_arm")
        self.assertIn("ok", self.replace(self.uri("law", "sticky"), {"law": new}))
        s = self.law_status("sticky", lambda s: s["text"] == new and s["error"] is None,
                            "a later good swap clears the error")

    def test_law_whose_superior_controller_has_no_stimulus_is_lost(self):
        if self.get(self.uri("reference", "stereo.red"))["value"] is not None:
            self.skipTest("the red object is in view")
        law = f"hooke({self.res('right_hand.position')}, {self.res('stereo.red')}, {self.res('right_arm')})"
        status = self.law_status_after_start("lost", law, lambda s: s["phase"] == "lost")
        self.assertEqual(status["state"], "-")
        self.assertEqual(status["controllers"][0]["predicate"], "-")

    def law_status_after_start(self, name, law, done):
        self.start_law(name, law)
        return self.law_status(name, done, f"law {name}")

    def test_law_name_that_is_not_a_uri_segment_is_invalid_state(self):
        for name in ("a b", "x" * 65, "a/b", "", "*"):
            with self.subTest(name=name):
                self.error(self.manager, {"v": 1, "op": "update",
                                          "patch": {"start": {"name": name, "law": self.centring()}}},
                           "invalid_state")

    def test_manager_notifies_after_an_accepted_update(self):
        key = self.manager + "/@state"
        self.assertEqual(self.ok(self.manager, {"v": 1, "op": "subscribe"}), key)
        got = queue.Queue()
        sub = self.session.declare_subscriber(key, lambda s: got.put(json.loads(s.payload.to_bytes())))
        try:
            note = self.first_notification(self.manager, {"remove_reference": "never_made"}, got, wait=0.2)
        finally:
            sub.undeclare()
        self.assertEqual(set(note), {"v", "seq", "state"}, note)
        self.assertLessEqual({"laws", "errors", "references"}, set(note["state"]), note)

    def test_law_publishes_its_status_every_cycle_with_seq_up_by_one(self):
        self.running_law("notes", self.centring())
        key = self.uri("law", "notes")
        self.assertEqual(self.ok(key, {"v": 1, "op": "subscribe"}), key + "/@state")
        notes = self.collect(key + "/@state", 30)
        for note in notes:
            self.assertEqual(set(note), {"v", "seq", "state"}, note)
            self.assertEqual(note["v"], 1)
            self.assertIn(note["state"]["phase"], PHASES)
        seqs = [n["seq"] for n in notes]
        self.assertEqual([b - a for a, b in zip(seqs, seqs[1:])], [1] * (len(seqs) - 1), seqs)
        cycles = [n["state"]["cycle"] for n in notes]
        self.assertEqual([b - a for a, b in zip(cycles, cycles[1:])], [1] * (len(cycles) - 1), cycles)


class EndedLaws(Sim):
    def test_manager_keeps_at_most_32_ended_laws_forgetting_the_oldest(self):
        law = f"manipulability({self.res('right_hand.joints')}, {self.res('right_hand')})"
        names = [f"end{i:02d}" for i in range(35)]
        for name in names:
            self.start_law(name, law, wait_listed=False)
            self.poll(lambda: self.get(self.manager), lambda m: m["laws"].get(name, {}).get("phase") == "failed",
                      f"{name} fails", interval=0.01)
        laws = self.get(self.manager)["laws"]
        ended = [n for n in names if n in laws]
        self.assertEqual(len(ended), 32, sorted(laws))
        self.assertEqual(ended, names[-32:], "the oldest are forgotten first")


# ==============================================================================================
# References a client sets
# ==============================================================================================


class References(Sim):
    def head_type(self):
        return self.get(self.uri("sensor", "head.joints"))["type"]

    def make_reference(self, name, value=(0.0, 0.35)):
        body = self.update(self.manager, {"reference": {"name": name, "type": self.head_type(),
                                                        "value": list(value) if value is not None else None}})
        self.assertIn("ok", body, body)
        self.addCleanup(self.remove_quietly, name)
        key = self.uri("reference", name)
        self.poll(lambda: self.is_live(key), bool, f"{key} is served")
        return key

    def remove_quietly(self, name):
        try:
            self.session.get(self.manager, payload=encode({"v": 1, "op": "update",
                                                           "patch": {"remove_reference": name}}),
                             timeout=TIMEOUT).recv()
        except Exception:
            pass

    def test_reference_request_serves_a_reference_listed_by_the_manager(self):
        key = self.make_reference("listed")
        m = self.get(self.manager)
        self.assertEqual(m["references"].get("listed"), key, m)
        e = self.entry("reference", "listed")
        self.assertEqual(e["contract"], {"name": "cb.reference", "version": 1}, e)
        self.assertEqual(e["type"], "configuration(pan_tilt, 2)", e)
        self.assertEqual(e["status"], "running", e)

    def test_client_reference_state_has_its_type_and_value(self):
        key = self.make_reference("shape", [0.25, 0.5])
        s = self.get(key)
        self.assertLessEqual({"type", "value", "time", "maps", "jacobians"}, set(s), s)
        self.assertEqual(s["type"], self.head_type())
        self.assertEqual(s["value"], [0.25, 0.5])
        self.assertTrue(s["time"] is None or is_number(s["time"]), s)

    def test_client_reference_may_start_without_a_value(self):
        key = self.make_reference("empty", None)
        self.assertIsNone(self.get(key)["value"])

    def test_update_value_sets_the_reference(self):
        key = self.make_reference("settable")
        body = self.update(key, {"value": [0.1, 0.2]})
        self.assertEqual(body.get("ok", {}).get("value"), [0.1, 0.2], body)
        self.assertEqual(self.get(key)["value"], [0.1, 0.2])

    def test_update_value_null_clears_the_reference(self):
        key = self.make_reference("nullable")
        body = self.update(key, {"value": None})
        self.assertIn("ok", body, body)
        self.assertIsNone(self.get(key)["value"])

    def test_replace_value_sets_the_reference(self):
        key = self.make_reference("replaceable")
        body = self.replace(key, {"value": [-0.1, 0.3]})
        self.assertEqual(body.get("ok", {}).get("value"), [-0.1, 0.3], body)

    def test_wrong_dimension_value_is_invalid_state_and_the_old_value_stays(self):
        key = self.make_reference("dimension", [0.3, 0.4])
        for value in ([0.1], [0.1, 0.2, 0.3], []):
            with self.subTest(value=value):
                self.error(key, {"v": 1, "op": "update", "patch": {"value": value}}, "invalid_state")
        self.assertEqual(self.get(key)["value"], [0.3, 0.4])

    def test_wrong_shape_value_is_invalid_state(self):
        key = self.make_reference("wrongshape", [0.3, 0.4])
        for patch in ({"value": "up"}, {"value": [0.1, "a"]}, {"bogus": 1}, {"value": [0.1, 0.2], "bogus": 1}):
            with self.subTest(patch=patch):
                self.error(key, {"v": 1, "op": "update", "patch": patch}, "invalid_state")
        self.assertEqual(self.get(key)["value"], [0.3, 0.4])

    def test_numbers_survive_the_trip_exactly(self):
        key = self.make_reference("exact")
        for value in ([0.1, 1 / 3], [5e-324, -2.2250738585072014e-308], [1.7976931348623157e308, -0.0],
                      [123456789.12345678, 2.0 ** 53 + 2]):
            with self.subTest(value=value):
                body = self.update(key, {"value": value})
                self.assertIn("ok", body, body)
                back = self.get(key)["value"]
                self.assertEqual([float(x).hex() for x in back], [float(x).hex() for x in value])
                self.assertEqual([math.copysign(1, x) for x in back], [math.copysign(1, x) for x in value])

    def test_name_already_served_is_refused_in_errors(self):
        body = self.update(self.manager, {"reference": {"name": "stereo.red", "type": {"kind": "position"},
                                                        "value": None}})
        self.assertIn("ok", body, body)
        m = self.poll(lambda: self.get(self.manager), lambda m: "stereo.red" in m["errors"],
                      "the refusal is listed in errors")
        self.assertNotIn("stereo.red", m["references"])
        self.assertEqual(self.get(self.uri("reference", "stereo.red"))["type"], {"kind": "position"})

    def test_remove_reference_withdraws_it(self):
        key = self.make_reference("removed")
        self.assertIn("ok", self.update(self.manager, {"remove_reference": "removed"}))
        self.poll(lambda: self.is_live(key), lambda live: not live, "the removed reference's token goes")
        self.assertNotIn("removed", self.get(self.manager)["references"])
        self.poll(lambda: self.replies(key, {"v": 1, "op": "get"}), lambda rs: rs == [],
                  "the removed reference gets no reply")

    def test_client_reference_may_be_dropped(self):
        key = self.make_reference("droppable")
        self.assertEqual(self.drop(key), {"v": 1, "ok": None})
        self.poll(lambda: self.is_live(key), lambda live: not live, "the dropped reference's token goes")

    def test_reference_notifications_carry_each_new_state_with_seq_up_by_one(self):
        key = self.make_reference("notified")
        where = self.ok(key, {"v": 1, "op": "subscribe"})
        self.assertEqual(where, key + "/@state")
        got = queue.Queue()
        sub = self.session.declare_subscriber(where, lambda s: got.put(json.loads(s.payload.to_bytes())))
        try:
            self.first_notification(key, {"value": [0.0, 0.0]}, got)
            self.drain(got)
            values = [[0.01 * i, 0.5] for i in range(1, 8)]
            for value in values:
                self.assertIn("ok", self.update(key, {"value": value}))
            notes = []
            for _ in values:
                notes.append(got.get(timeout=TIMEOUT))
        finally:
            sub.undeclare()
        for note in notes:
            self.assertEqual(set(note), {"v", "seq", "state"}, note)
            self.assertEqual(note["v"], 1)
        self.assertEqual([n["state"]["value"] for n in notes], values)
        seqs = [n["seq"] for n in notes]
        self.assertEqual(seqs, list(range(seqs[0], seqs[0] + len(values))), seqs)

    def test_refused_update_publishes_no_notification(self):
        key = self.make_reference("quiet")
        got = queue.Queue()
        sub = self.session.declare_subscriber(key + "/@state", lambda s: got.put(json.loads(s.payload.to_bytes())))
        try:
            deadline = time.monotonic() + TIMEOUT
            while True:
                self.update(key, {"value": [0.0, 0.0]})
                try:
                    first = got.get(timeout=0.1)
                    break
                except queue.Empty:
                    self.assertLess(time.monotonic(), deadline, "no notification arrived")
            time.sleep(0.1)
            while not got.empty():
                first = got.get()
            self.error(key, {"v": 1, "op": "update", "patch": {"value": [1.0]}}, "invalid_state")
            self.update(key, {"value": [0.2, 0.2]})
            note = got.get(timeout=TIMEOUT)
        finally:
            sub.undeclare()
        self.assertEqual(note["state"]["value"], [0.2, 0.2])
        self.assertEqual(note["seq"], first["seq"] + 1, "the refused update changed nothing")

    def test_updates_run_one_at_a_time_in_arrival_order(self):
        key = self.make_reference("ordered")
        values = [[0.001 * i, -0.001 * i] for i in range(40)]
        handlers = [self.session.get(key, payload=encode({"v": 1, "op": "update", "patch": {"value": v}}),
                                     timeout=TIMEOUT) for v in values]
        for value, handler in zip(values, handlers):
            rs = list(handler)
            self.assertEqual(len(rs), 1)
            body = self.check_reply(rs[0], key)
            self.assertEqual(body.get("ok", {}).get("value"), value, "each update replies with its own state")
        self.assertEqual(self.get(key)["value"], values[-1])

    def test_reference_name_that_is_not_a_uri_segment_is_invalid_state(self):
        for name in ("bad name", "x" * 65, "a/b", ""):
            with self.subTest(name=name):
                self.error(self.manager, {"v": 1, "op": "update", "patch": {"reference": {
                    "name": name, "type": self.head_type(), "value": None}}}, "invalid_state")

    def test_law_on_a_reference_without_value_is_lost(self):
        self.make_reference("blank", None)
        self.start_law("blanklaw", f"hooke({self.res('head.joints')}, {self.res('blank')}, {self.res('head')})")
        status = self.law_status("blanklaw", lambda s: s["phase"] == "lost", "the law without stimulus is lost")
        self.assertEqual(status["state"], "-")

    def test_lost_stimulus_forgets_quiescence(self):
        key = self.make_reference("forget", [0.1, 0.3])
        self.start_law("forgetting", f"hooke({self.res('head.joints')}, {self.res('forget')}, {self.res('head')})")
        self.law_status("forgetting", lambda s: s["phase"] == "quiescent", "the law converges")
        got = queue.Queue()
        sub = self.session.declare_subscriber(self.uri("law", "forgetting") + "/@state",
                                              lambda s: got.put(json.loads(s.payload.to_bytes())["state"]))
        try:
            self.poll(lambda: got.qsize(), lambda n: n > 0, "law notifications arrive")
            self.assertIn("ok", self.update(key, {"value": None}))
            states = []
            deadline = time.monotonic() + TIMEOUT
            while "-" not in [s["state"] for s in states]:
                self.assertLess(time.monotonic(), deadline, "the stimulus is lost")
                states.append(got.get(timeout=TIMEOUT))
            # The same value again: the head is already there, but the predicate must start over.
            self.assertIn("ok", self.update(key, {"value": [0.1, 0.3]}))
            after = []
            while "1" not in [s["state"] for s in after]:
                self.assertLess(time.monotonic(), deadline, "the law converges again")
                s = got.get(timeout=TIMEOUT)
                if s["state"] != "-" or after:
                    after.append(s)
        finally:
            sub.undeclare()
        self.assertNotEqual(after[0]["state"], "1",
                            f"quiescent at once after the stimulus came back: {[s['state'] for s in after]}")
        self.assertIn("0", [s["state"] for s in after])

    def test_law_follows_a_client_reference(self):
        key = self.make_reference("look", [0.3, 0.2])
        self.running_law("looking", f"hooke({self.res('head.joints')}, {self.res('look')}, {self.res('head')})")
        head = self.uri("sensor", "head.joints")

        def near(target):
            return lambda v: v is not None and all(abs(a - b) < 0.02 for a, b in zip(v, target))

        self.poll(lambda: self.get(head)["value"], near([0.3, 0.2]), "the head looks where the reference says")
        self.assertIn("ok", self.update(key, {"value": [-0.3, 0.5]}))
        self.poll(lambda: self.get(head)["value"], near([-0.3, 0.5]), "the head follows the reference")
        status = self.get(self.uri("law", "looking"))
        self.assertEqual(status["law"]["controllers"][0]["reference"], self.res("look"))


# ==============================================================================================
# Quiescence and its hysteresis
# ==============================================================================================


class Quiescence(Sim):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()
        cls.law = f"joint_centring({cls.res('head.joints')}, {cls.res('head')})"
        cls.session.get(cls.uri("manager", "laws"), payload=encode(
            {"v": 1, "op": "update", "patch": {"start": {"name": "centre", "law": cls.law}}}), timeout=TIMEOUT).recv()

    def quiescent_status(self):
        return self.law_status("centre", lambda s: s["phase"] == "quiescent", "the converged law is quiescent")

    def test_converged_law_becomes_quiescent(self):
        status = self.quiescent_status()
        self.assertEqual(status["state"], "1")
        self.assertEqual([c["predicate"] for c in status["controllers"]], ["1"])
        # The manager's listing follows its laws within a moment (it is refreshed, not notified).
        self.poll(lambda: self.get(self.manager)["laws"]["centre"]["phase"], lambda p: p == "quiescent",
                  "the manager lists the law as quiescent")

    def test_quiescent_law_stays_quiescent_across_later_reads(self):
        first = self.quiescent_status()
        reads = []
        deadline = time.monotonic() + 2.5
        while time.monotonic() < deadline:
            reads.append(self.get(self.uri("law", "centre")))
            time.sleep(0.03)
        chatter = [(s["cycle"], s["phase"], s["state"]) for s in reads if s["phase"] != "quiescent" or s["state"] != "1"]
        self.assertEqual(chatter, [], "once quiescent, it stays quiescent")
        self.assertGreater(reads[-1]["cycle"], first["cycle"] + 50, "many cycles passed")

    def test_quiescent_law_notifies_no_chatter(self):
        self.quiescent_status()
        notes = self.collect(self.uri("law", "centre") + "/@state", 150)
        chatter = [(n["state"]["cycle"], n["state"]["phase"], n["state"]["state"]) for n in notes
                   if n["state"]["phase"] != "quiescent" or n["state"]["state"] != "1"]
        self.assertEqual(chatter, [], "every cycle's status stays quiescent")

    def test_quiescent_controller_service_stays_quiescent(self):
        self.quiescent_status()
        key = self.uri("controller", "centre.0")
        for _ in range(30):
            self.assertEqual(self.get(key)["predicate"], "1")
            time.sleep(0.03)


# ==============================================================================================
# The schema store
# ==============================================================================================


class Store(Sim):
    STORE = True

    @property
    def key(self):
        return self.uri("memory", "schemas")

    def test_store_is_served_with_its_token_and_contract(self):
        self.assertTrue(self.is_live(self.key))
        e = self.entry("memory", "schemas")
        self.assertEqual(e["contract"], {"name": "cb.schema_store", "version": 1}, e)
        self.assertEqual(e["status"], "running")

    def test_get_lists_dir_and_schemas(self):
        s = self.get(self.key)
        self.assertLessEqual({"dir", "schemas"}, set(s), s)
        self.assertEqual(os.path.realpath(s["dir"]), os.path.realpath(self.store_dir))
        self.assertIsInstance(s["schemas"], dict)

    def test_get_reads_the_directory_at_each_request_and_lists_unreadable_files(self):
        # PROTOCOL.md does not name the files; `<name>.schema.json` is the store's own naming.
        path = os.path.join(self.store_dir, "torn.schema.json")
        with open(path, "w") as f:
            f.write('{"version": 2, "na')
        self.addCleanup(os.remove, path)
        s = self.get(self.key)
        self.assertIn("torn", s["schemas"], s)
        self.assertIsInstance(s["schemas"]["torn"].get("unreadable"), str, s)
        self.assertTrue(s["schemas"]["torn"]["unreadable"])

    def test_bad_save_is_invalid_state_and_nothing_is_lost(self):
        path = os.path.join(self.store_dir, "keep.schema.json")
        with open(path, "w") as f:
            f.write('{"torn')
        self.addCleanup(os.remove, path)
        before = self.get(self.key)
        files = sorted(os.listdir(self.store_dir))
        message = self.error(self.key, {"v": 1, "op": "update", "patch": {"save": 3}}, "invalid_state")
        self.assertTrue(message)
        self.assertEqual(self.get(self.key), before)
        self.assertEqual(sorted(os.listdir(self.store_dir)), files)
        with open(path) as f:
            self.assertEqual(f.read(), '{"torn')

    def test_schema_that_does_not_check_is_invalid_state(self):
        before = sorted(os.listdir(self.store_dir))
        self.error(self.key, {"v": 1, "op": "update", "patch": {"save": {}}}, "invalid_state")
        self.error(self.key, {"v": 1, "op": "update", "patch": {"save": {"version": 2, "name": "x"}}},
                   "invalid_state")
        self.assertEqual(sorted(os.listdir(self.store_dir)), before)

    def test_request_that_does_not_parse_is_invalid_state(self):
        for patch in ({"bogus": 1}, {"remove": 3}, 3):
            with self.subTest(patch=patch):
                self.error(self.key, {"v": 1, "op": "update", "patch": patch}, "invalid_state")

    def test_remove_of_a_missing_name_is_invalid_state(self):
        self.error(self.key, {"v": 1, "op": "update", "patch": {"remove": "no_such_schema"}}, "invalid_state")

    def test_store_refuses_drop_with_forbidden_and_keeps_serving(self):
        self.error(self.key, {"v": 1, "op": "drop"}, "forbidden")
        self.assertIn("schemas", self.get(self.key))
        self.assertTrue(self.is_live(self.key))


if __name__ == "__main__":
    unittest.main()
