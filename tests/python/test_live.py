"""A Python client of a simulated robot, written from docs/PROTOCOL.md: it lists the robot's
typed resources, reads a sensor, starts a control law through the law manager, watches the
law's status converge, and stops it; learns a schema spec through the node's learner and finds
it in the store; bad requests get clear errors.

Starts `cb sim dexter` (path from $CB, default target/debug/cb) on a free loopback port and
kills it at the end. Run: python -m unittest tests/python/test_live.py
"""

import json
import os
import queue
import socket
import subprocess
import sys
import tempfile
import threading
import time
import unittest

import zenoh

TIMEOUT = 10.0
# A learning run's episodes are actor trees in the simulator's process.
LEARN_TIMEOUT = 120.0


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def open_session(endpoint, mode):
    """A Zenoh session joining `endpoint` as a `peer` or as a `client` of the router there."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def wait_for_robot(session, why):
    """Waits until `session` sees a robot's effectors (their liveliness tokens)."""
    deadline = time.time() + TIMEOUT
    while not Live.live_keys_of(session, "effector"):
        assert time.time() < deadline, why
        time.sleep(0.1)


class Live(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        exe = os.environ.get("CB", "target/debug/cb")
        cls.store = tempfile.TemporaryDirectory()
        cls.sim = subprocess.Popen(
            [exe, "sim", "dexter", "--listen", endpoint, "--name", "pydexter", "--store", cls.store.name],
            stdout=subprocess.PIPE,
            text=True,
        )
        line = cls.sim.stdout.readline()
        assert line.startswith("serving dexter"), line
        cls.session = open_session(endpoint, "peer")
        wait_for_robot(cls.session, "the simulator did not come up")

    @classmethod
    def tearDownClass(cls):
        cls.session.close()
        cls.sim.kill()
        cls.sim.wait()
        cls.store.cleanup()

    @staticmethod
    def live_keys_of(session, kind):
        keys = [str(r.ok.key_expr) for r in session.liveliness().get("cb/@live/**", timeout=TIMEOUT) if r.ok]
        return [k for k in keys if k.split("/")[3] == kind]

    def request(self, key, payload):
        replies = list(self.session.get(key, payload=json.dumps(payload).encode(), timeout=TIMEOUT))
        self.assertEqual(len(replies), 1, key)
        self.assertIsNotNone(replies[0].ok, key)
        return json.loads(replies[0].ok.payload.to_bytes())

    def get(self, key):
        reply = self.request(key, {"v": 1, "op": "get"})
        self.assertIn("ok", reply, reply)
        return reply["ok"]

    def test_lists_typed_resources_from_the_directory(self):
        entries = []
        for r in self.session.get("cb/@dir/*", timeout=TIMEOUT):
            if r.ok:
                entries += json.loads(r.ok.payload.to_bytes())["ok"]
        by_uri = {(e["uri"]["kind"], e["uri"]["name"]): e for e in entries if e["uri"]["node"] == "pydexter"}
        sensors = {e["uri"]["name"]: e["type"] for e in by_uri.values() if e["uri"]["kind"] == "sensor"}
        self.assertEqual(sensors["right_hand.position"], "position")
        self.assertEqual(sensors["right_arm.joints"], "configuration(dexter.right_arm, 7)")
        effectors = [e for e in by_uri.values() if e["uri"]["kind"] == "effector"]
        self.assertEqual({e["contract"]["name"] for e in effectors}, {"cb.effector"})
        potentials = {e["uri"]["name"] for e in by_uri.values() if e["uri"]["kind"] == "potential"}
        self.assertIn("hooke", potentials)

    def test_reads_a_sensor_with_its_jacobian(self):
        state = self.get("cb/pydexter/sensor/right_hand.position")
        self.assertEqual(state["type"], {"kind": "position"})
        self.assertEqual(len(state["value"]), 3)
        self.assertEqual(state["maps"], ["right_arm"])
        block = state["jacobians"][0]
        self.assertEqual(block["effector"], "right_arm")
        self.assertEqual((block["jacobian"]["rows"], block["jacobian"]["cols"]), (3, 7))
        self.assertEqual(len(block["jacobian"]["data"]), 21)

    def test_starts_a_law_watches_it_converge_and_stops_it(self):
        manager = "cb/pydexter/manager/laws"
        law = "joint_centring(pydexter/head.joints, pydexter/head)"
        reply = self.request(manager, {"v": 1, "op": "update", "patch": {"start": {"name": "centre", "law": law}}})
        self.assertIn("ok", reply, reply)
        deadline = time.time() + TIMEOUT
        status = None
        while time.time() < deadline:
            replies = list(self.session.get("cb/pydexter/law/centre", payload=json.dumps({"v": 1, "op": "get"}).encode(), timeout=TIMEOUT))
            if replies and replies[0].ok:
                status = json.loads(replies[0].ok.payload.to_bytes())["ok"]
                if status["phase"] == "quiescent":
                    break
            time.sleep(0.05)
        self.assertIsNotNone(status, "the law appeared")
        self.assertEqual(status["phase"], "quiescent", status)
        self.assertEqual(status["state"], "1")
        self.assertEqual(status["text"], law)
        head = self.get("cb/pydexter/sensor/head.joints")["value"]
        # The tilt range is [-0.6, 1.3]: centred at 0.35; the pan range is symmetric.
        self.assertAlmostEqual(head[0], 0.0, places=2)
        self.assertAlmostEqual(head[1], 0.35, places=2)
        self.assertIn("centre", self.get(manager)["laws"])
        self.request(manager, {"v": 1, "op": "update", "patch": {"stop": "centre"}})
        deadline = time.time() + TIMEOUT
        while "centre" in self.get(manager)["laws"]:
            self.assertLess(time.time(), deadline, "the law stopped")
            time.sleep(0.05)

    def test_learns_a_schema_spec_through_the_learner(self):
        learner = "cb/pydexter/manager/learning"
        spec = {
            "name": "pyglance", "robot": "dexter", "goals": ["1"],
            "state": ["hooke(right_camera.red, middle, head)"],
            "actions": [{"name": "centre", "law": "hooke(right_camera.red, middle, head)"}],
            "references": [{"name": "middle", "value": [0.0, 0.0]}],
            "learning": {"episodes": 4, "seeds": 2, "evaluations": 1},
            # Judged against the model of a short reference run (every episode an actor tree).
            "judge": {"reference_episodes": 20},
        }
        done = threading.Event()
        seen = []

        def on_status(sample):
            status = json.loads(sample.payload.to_bytes())["state"]
            seen.append(status)
            if status["phase"] in ("done", "failed", "stopped"):
                done.set()

        subscriber = self.session.declare_subscriber("cb/pydexter/learner/py1/@state", on_status)
        try:
            reply = self.request(learner, {"v": 1, "op": "update", "patch": {"start": {"run": "py1", "spec": spec}}})
            self.assertIn("ok", reply, reply)
            self.assertTrue(done.wait(LEARN_TIMEOUT), seen)
            self.assertEqual(seen[0]["phase"], "judging", "the run is watched from its start")
        finally:
            subscriber.undeclare()
        last = seen[-1]
        self.assertEqual(last["phase"], "done", last)
        self.assertEqual(last["saved"], "pyglance")
        self.assertEqual(last["done"], 8)
        self.assertEqual(len(last["to_optimal"]), 2)
        self.assertEqual(self.get(learner)["runs"]["py1"]["phase"], "done")
        self.assertIn("pyglance", self.get("cb/pydexter/memory/schemas")["schemas"])
        # A spec that does not check is refused at once, with the reason.
        spec["state"] = ["hooke(nose.red, middle, head)"]
        reply = self.request(learner, {"v": 1, "op": "update", "patch": {"start": {"run": "py2", "spec": spec}}})
        self.assertEqual(reply["error"]["code"], "invalid_state")
        self.assertIn("no resource `nose.red` on dexter", reply["error"]["message"])

    def test_bad_requests_get_clear_errors(self):
        manager = "cb/pydexter/manager/laws"
        reply = self.request(manager, {"v": 1, "op": "update", "patch": {"start": {"name": "x", "law": "spring(a/b, a/c)"}}})
        self.assertEqual(reply["error"]["code"], "invalid_state")
        self.assertIn("not a potential", reply["error"]["message"])
        reply = self.request(manager, {"v": 1, "op": "update", "patch": {"launch": 1}})
        self.assertEqual(reply["error"]["code"], "invalid_state")
        # Ill-typed: a position cannot drive the head directly; the error shows in the manager.
        law = "hooke(pydexter/right_hand.position, pydexter/stereo.red, pydexter/head)"
        self.request(manager, {"v": 1, "op": "update", "patch": {"start": {"name": "bad", "law": law}}})
        deadline = time.time() + TIMEOUT
        while "bad" not in self.get(manager)["errors"]:
            self.assertLess(time.time(), deadline)
            time.sleep(0.05)
        self.assertIn("head", self.get(manager)["errors"]["bad"])
        # A command of the wrong dimension is refused, and the effector keeps serving.
        reply = self.request("cb/pydexter/effector/head", {"v": 1, "op": "update", "patch": {"command": [0.1]}})
        self.assertEqual(reply["error"]["code"], "invalid_state")
        self.assertIn("2 joints, got 1", reply["error"]["message"])
        self.assertEqual(len(self.get("cb/pydexter/effector/head")["position"]), 2)


class Routed(unittest.TestCase):
    """A routed deployment: `cb router`, `cb sim` as its client, a law from `cb run` as another,
    and Python clients through it (this session, and the documented frame reader), none of them
    talking to another directly; the router killed and started again under the running law."""

    @classmethod
    def setUpClass(cls):
        cls.endpoint = f"tcp/127.0.0.1:{free_port()}"
        exe = os.environ.get("CB", "target/debug/cb")
        cls.start_router()
        cls.sim = subprocess.Popen(
            [exe, "sim", "dexter", "--mode", "client", "--connect", cls.endpoint, "--name", "routed"],
            stdout=subprocess.DEVNULL,
        )
        cls.session = open_session(cls.endpoint, "client")
        wait_for_robot(cls.session, "the simulator did not come up through the router")

    @classmethod
    def tearDownClass(cls):
        cls.session.close()
        for child in (cls.sim, cls.router):
            child.kill()
            child.wait()
        cls.router.stdout.close()

    @classmethod
    def start_router(cls):
        exe = os.environ.get("CB", "target/debug/cb")
        cls.router = subprocess.Popen([exe, "router", "--listen", cls.endpoint], stdout=subprocess.PIPE, text=True)
        line = cls.router.stdout.readline()
        assert "listening on" in line, line

    def test_a_law_through_the_router_reads_lost_while_it_is_gone_and_resumes(self):
        # The law in a process of its own (`cb run`, a client too), sweeping the head far out.
        exe = os.environ.get("CB", "target/debug/cb")
        run = subprocess.Popen(
            [exe, "run", "hooke(routed/head.joints, pyrun/look, routed/head)", "--ref", "look=2.4,1.2",
             "--node", "pyrun", "--hold", "--limit", "60", "--mode", "client", "--connect", self.endpoint],
            stdout=subprocess.PIPE, text=True)
        lines = queue.Queue()
        threading.Thread(target=lambda: [lines.put(l) for l in run.stdout], daemon=True).start()

        def until(states):
            deadline = time.time() + 30
            while True:
                self.assertLess(time.time(), deadline, f"cb run never printed a state in {states}")
                try:
                    line = lines.get(timeout=1)
                except queue.Empty:
                    continue
                if any(f"state {s} " in line for s in states):
                    return line

        try:
            until(["0", "1"])
            self.router.kill()
            self.router.wait()
            self.router.stdout.close()
            lost = until(["-"])
            self.assertIn("phi -", lost)
            self.assertIsNone(run.poll(), "the law keeps running, commanding nothing")
            self.start_router()
            until(["0", "1"])
            # This session is back as well.
            wait_for_robot(self.session, "this client did not find the robot again")
        finally:
            run.kill()
            run.wait()
            run.stdout.close()

    def test_reads_a_sensor_through_the_router(self):
        replies = list(self.session.get("cb/routed/sensor/right_hand.position",
                                        payload=json.dumps({"v": 1, "op": "get"}).encode(), timeout=TIMEOUT))
        self.assertEqual(len(replies), 1)
        state = json.loads(replies[0].ok.payload.to_bytes())["ok"]
        self.assertEqual(state["type"], {"kind": "position"})
        self.assertEqual(len(state["value"]), 3)

    def test_read_frames_example_reads_frames_through_the_router(self):
        for packed in ([], ["--packed"]):
            out = subprocess.run(
                [sys.executable, "examples/python/read_frames.py", "--mode", "client", "--connect", self.endpoint,
                 "--node", "routed", "--frames", "3", *packed],
                capture_output=True, text=True, timeout=60)
            self.assertEqual(out.returncode, 0, out.stderr)
            self.assertEqual(out.stdout.count("\nframe "), 3, out.stdout)


if __name__ == "__main__":
    unittest.main()
