"""A Python client written from docs/PROTOCOL.md alone: it finds a Rust node's service and
calls Get and Update on it, checks the error replies, and receives a notification.

Starts `cb-runtime-serve` (path from $CB_RUNTIME_SERVE, default target/debug/cb-runtime-serve)
on a free loopback port and kills it at the end. Run: python -m unittest tests/python/test_protocol.py
"""

import json
import os
import queue
import socket
import subprocess
import unittest

import zenoh

TIMEOUT = 10.0


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Protocol(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        exe = os.environ.get("CB_RUNTIME_SERVE", "target/debug/cb-runtime-serve")
        cls.server = subprocess.Popen([exe, "pynode", endpoint], stdout=subprocess.PIPE, text=True)
        line = cls.server.stdout.readline()
        assert line.startswith("ready cb/pynode/reference/posture"), line
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        cls.session = zenoh.open(conf)
        cls.key = "cb/pynode/reference/posture"

    @classmethod
    def tearDownClass(cls):
        cls.session.close()
        cls.server.kill()
        cls.server.wait()

    def request(self, payload):
        """One Zenoh get; returns the decoded reply."""
        body = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
        replies = list(self.session.get(self.key, payload=body, timeout=TIMEOUT))
        self.assertEqual(len(replies), 1)
        reply = replies[0]
        self.assertIsNotNone(reply.ok, "the service answers with a sample")
        return json.loads(reply.ok.payload.to_bytes())

    def test_lookup_finds_the_service_by_liveliness_and_directory(self):
        tokens = [r.ok.key_expr for r in self.session.liveliness().get("cb/@live/**", timeout=TIMEOUT) if r.ok]
        self.assertIn("cb/@live/pynode/reference/posture", [str(k) for k in tokens])
        entries = []
        for r in self.session.get("cb/@dir/*", timeout=TIMEOUT):
            if r.ok:
                reply = json.loads(r.ok.payload.to_bytes())
                self.assertEqual(reply["v"], 1)
                entries.extend(reply["ok"])
        [entry] = [e for e in entries if e["uri"]["name"] == "posture"]
        self.assertEqual(entry["contract"], {"name": "posture", "version": 1})
        self.assertEqual(entry["type"], "configuration(arm, 3)")
        self.assertEqual(entry["status"], "running")

    def test_get_and_update(self):
        reply = self.request({"v": 1, "op": "replace", "state": [0.5, 1.5, 2.5]})
        self.assertEqual(reply, {"v": 1, "ok": [0.5, 1.5, 2.5]})
        self.assertEqual(self.request({"v": 1, "op": "get"})["ok"], [0.5, 1.5, 2.5])
        reply = self.request({"v": 1, "op": "update", "patch": [1.0, 2.0, 3.0]})
        self.assertEqual(reply["ok"], [1.0, 2.0, 3.0])

    def test_bad_requests_get_structured_errors_and_the_service_keeps_serving(self):
        before = self.request({"v": 1, "op": "get"})["ok"]
        cases = [
            (b"not json", "bad_json"),
            ({"v": 1, "op": "explode"}, "unknown_op"),
            ({"v": 2, "op": "get"}, "unsupported_version"),
            ({"op": "get"}, "bad_request"),
            ({"v": 1, "op": "replace", "state": [1, 2]}, "invalid_state"),
            (b" " * ((1 << 20) + 1), "too_large"),
        ]
        for payload, code in cases:
            reply = self.request(payload)
            self.assertEqual(reply["error"]["code"], code, reply)
            self.assertTrue(reply["error"]["message"])
        self.assertEqual(self.request({"v": 1, "op": "get"})["ok"], before)

    def test_subscribe_receives_notifications(self):
        where = self.request({"v": 1, "op": "subscribe"})["ok"]
        self.assertEqual(where, self.key + "/@state")
        got = queue.Queue()
        sub = self.session.declare_subscriber(where, lambda sample: got.put(json.loads(sample.payload.to_bytes())))
        try:
            # The subscription takes a moment to reach the publisher: change until one arrives.
            for i in range(100):
                self.request({"v": 1, "op": "replace", "state": [float(i), 0.0, 0.0]})
                try:
                    note = got.get(timeout=0.1)
                    break
                except queue.Empty:
                    continue
            else:
                self.fail("no notification arrived")
            self.assertEqual(note["v"], 1)
            self.assertIsInstance(note["seq"], int)
            self.assertEqual(len(note["state"]), 3)
        finally:
            sub.undeclare()


if __name__ == "__main__":
    unittest.main()
