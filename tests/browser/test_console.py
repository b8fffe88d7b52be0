"""The browser console (`cb console`) in real Chromium, against `cb sim dexter`.

Starts the simulator and the console on free loopback ports, drives Debian's Chromium through
its chromedriver (Selenium, nothing downloaded), and kills both processes at the end. Checks:
the console's API refuses bad requests with clear errors and keeps serving; the four boxes list
Dexter's resources, filtered by type with the reason shown for what cannot be chosen; the
README's reach law, built by clicks, runs until quiescent while its plot of phi falls; a
running law is changed (a controller removed) and stopped; a body of the robot's world is moved
from the page (and bad moves refused, on the page and by the API); the page says when it loses the
console's server and reconnects when the server is back. A screenshot of the Control tab is
written to target/console/control.png.

Run: CB=target/debug/cb python -m unittest -v tests/browser/test_console.py
(CHROMIUM and CHROMEDRIVER name the browser and its driver; default /usr/bin/chromium and
/usr/bin/chromedriver.)
"""

import json
import os
import socket
import subprocess
import tempfile
import time
import unittest
import urllib.error
import urllib.request

from selenium import webdriver
from selenium.common.exceptions import StaleElementReferenceException
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import Select, WebDriverWait

TIMEOUT = 20.0
REACH = "cb/dexter/law/reach"
SHOTS = os.path.join("target", "console")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Process:
    """A child process killed when the test is done with it."""

    def __init__(self, args, first_line):
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
        self.line = self.proc.stdout.readline()
        if not self.line.startswith(first_line):
            self.kill()
            raise AssertionError(f"{args[1]} did not start: {self.line!r}")

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        self.proc.stdout.close()


def start_console(exe, endpoints, port=0):
    connect = [arg for e in endpoints for arg in ("--connect", e)]
    console = Process(
        [exe, "console", "--port", str(port), *connect, "--node", f"console{os.getpid()}"],
        "console at http://",
    )
    console.url = console.line.split()[2]
    return console


class Console(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        exe = os.environ.get("CB", "target/debug/cb")
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        cls.exe, cls.endpoint = exe, endpoint
        cls.store = tempfile.TemporaryDirectory()
        cls.sim = Process(
            [exe, "sim", "dexter", "--listen", endpoint, "--store", cls.store.name], "serving dexter"
        )
        cls.ubot_endpoint = f"tcp/127.0.0.1:{free_port()}"
        cls.console = None
        try:
            # A second robot, for transfers onto it.
            cls.ubot = Process([exe, "sim", "ubot5", "--listen", cls.ubot_endpoint], "serving ubot5")
            cls.console = start_console(exe, [endpoint, cls.ubot_endpoint])
            cls.url = cls.console.url
            options = webdriver.ChromeOptions()
            options.binary_location = os.environ.get("CHROMIUM", "/usr/bin/chromium")
            cls.profile = tempfile.TemporaryDirectory()
            for flag in [
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--window-size=1400,1300",
                f"--user-data-dir={cls.profile.name}",
            ]:
                options.add_argument(flag)
            # The page's console messages, to fail on its errors.
            options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
            service = Service(executable_path=os.environ.get("CHROMEDRIVER", "/usr/bin/chromedriver"))
            cls.browser = webdriver.Chrome(service=service, options=options)
            cls.browser.set_page_load_timeout(TIMEOUT)
        except BaseException:
            cls.sim.kill()
            for p in [getattr(cls, "ubot", None), cls.console]:
                if p:
                    p.kill()
            raise
        os.makedirs(SHOTS, exist_ok=True)

    @classmethod
    def tearDownClass(cls):
        cls.browser.quit()
        cls.console.kill()
        cls.ubot.kill()
        cls.sim.kill()
        cls.profile.cleanup()
        cls.store.cleanup()

    def tearDown(self):
        # A script error in the page fails the test that caused it. (Refusals the tests provoke
        # are logged as failed loads of /api/ routes; the page shows them where they happened.)
        errors = [
            e["message"]
            for e in self.browser.get_log("browser")
            if e["level"] == "SEVERE"
            and not ("/api/" in e["message"] and "Failed to load resource" in e["message"])
        ]
        self.assertEqual(errors, [], "the page logged errors")

    # ---- helpers ----------------------------------------------------------------------------

    def http(self, method, path, body=None, raw=None, content_type="application/json"):
        """(status, JSON answer) of one request to the console's API."""
        data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
        request = urllib.request.Request(self.url.rstrip("/") + path, data=data, method=method)
        if data is not None:
            request.add_header("content-type", content_type)
        try:
            with urllib.request.urlopen(request, timeout=TIMEOUT) as response:
                return response.status, json.loads(response.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read())

    def wait(self, condition, why, timeout=TIMEOUT):
        # The page redraws a box when what it offers changes: an element found a moment ago
        # may be gone, so each condition finds its elements again.
        return WebDriverWait(
            self.browser,
            timeout,
            poll_frequency=0.1,
            ignored_exceptions=(StaleElementReferenceException,),
        ).until(lambda b: condition(b), message=why)

    def item(self, box, name):
        return self.wait(
            lambda b: b.find_element(By.CSS_SELECTOR, f'#box-{box} li[data-name="{name}"]'),
            f"{name} not in the {box} box",
        )

    def classes(self, box, name):
        return self.item(box, name).get_attribute("class").split()

    def click_legal(self, box, name):
        """Clicks an entry once it is legal, and waits until it shows as chosen."""

        def chosen(b):
            classes = self.classes(box, name)
            if "selected" in classes:
                return True
            if "legal" in classes:
                self.item(box, name).click()
            return False

        self.wait(chosen, f"{name} never became legal in the {box} box, or was not chosen")

    def add(self, potential, feedback, reference, effector):
        self.click_legal("potentials", potential)
        self.click_legal("feedback", feedback)
        if reference:
            self.click_legal("references", reference)
        self.click_legal("effectors", effector)
        add = self.browser.find_element(By.ID, "add")
        self.wait(lambda b: add.is_enabled(), "Add controller stayed disabled")
        add.click()

    def open_page(self):
        self.browser.get(self.url)
        self.wait(
            lambda b: b.find_element(By.ID, "connection").text == "connected",
            "the page did not connect",
        )

    def law_card(self, uri):
        return self.wait(
            lambda b: b.find_element(By.CSS_SELECTOR, f'article.law[data-uri="{uri}"]'),
            f"no card for {uri}",
        )

    def until_done(self, element, timeout):
        """The element that shows a run's progress, once its phase is `done`."""
        shown = self.browser.find_element(By.ID, element)
        self.wait(
            lambda b: shown.get_attribute("data-phase") == "done",
            f"the run did not finish: {shown.text!r}",
            timeout=timeout,
        )
        return shown

    def choose_schema(self, name):
        """Clicks a stored schema in the Schemas tab's list once it is listed."""
        self.wait(
            lambda b: b.find_element(By.CSS_SELECTOR, f'#schema-list li[data-name="{name}"]'),
            f"{name} is not listed",
        ).click()

    def stop_all(self):
        for uri in self.http("GET", "/api/directory")[1]["laws"]:
            _, node, _, name = uri.split("/")
            self.http("DELETE", f"/api/laws/{node}/{name}")

    # ---- tests ------------------------------------------------------------------------------

    def test_a_the_api_refuses_bad_requests_and_keeps_serving(self):
        # A write that is not JSON (what another site's form could send) is refused.
        status, answer = self.http(
            "POST", "/api/laws", raw=b"name=x", content_type="application/x-www-form-urlencoded"
        )
        self.assertEqual(status, 415)
        self.assertIn("content-type: application/json", answer["error"])
        status, answer = self.http("POST", "/api/options", raw=b"{not json")
        self.assertEqual(status, 400)
        self.assertIn("not what this route takes", answer["error"])
        status, answer = self.http("POST", "/api/options", {"potential": "gravity"})
        self.assertEqual(status, 422)
        self.assertIn("not a potential served here", answer["error"])
        status, answer = self.http("POST", "/api/options", {"colour": "red"})
        self.assertEqual(status, 400)
        self.assertIn("unknown field", answer["error"])
        wrong_effector = "hooke(dexter/right_hand.position, dexter/stereo.red, dexter/head)"
        status, answer = self.http("POST", "/api/laws", {"name": "bad", "law": wrong_effector})
        self.assertEqual(status, 422)
        self.assertIn("dexter/head", answer["error"])
        status, answer = self.http("POST", "/api/laws", {"name": "bad", "law": "hooke("})
        self.assertEqual(status, 422)
        good = "joint_centring(dexter/right_arm.joints, dexter/right_arm)"
        status, answer = self.http("POST", "/api/laws", {"name": "two words", "law": good})
        self.assertEqual(status, 422)
        self.assertIn("not a law name", answer["error"])
        status, answer = self.http("POST", "/api/laws", {"name": "x", "law": {"controllers": []}})
        self.assertEqual(status, 422)
        status, answer = self.http("DELETE", "/api/laws/dexter/nothing")
        self.assertEqual(status, 404)
        self.assertIn("no law `nothing` runs on `dexter`", answer["error"])
        status, answer = self.http("PUT", "/api/laws/dexter/nothing", {"law": good})
        self.assertEqual(status, 404)
        status, answer = self.http(
            "POST", "/api/references", {"name": "p", "like": "dexter/head.joints", "value": [1.0]}
        )
        self.assertEqual(status, 422)
        self.assertIn("configuration(pan_tilt, 2)", answer["error"])
        status, answer = self.http(
            "POST", "/api/references", {"name": "p", "like": "dexter/nose", "value": [1.0]}
        )
        self.assertEqual(status, 422)
        self.assertIn("no sensor named `dexter/nose`", answer["error"])
        status, answer = self.http("PUT", "/api/references/dexter/nothing", {"value": [1.0]})
        self.assertEqual(status, 404)
        status, answer = self.http("GET", "/no/such/page")
        self.assertEqual(status, 404)
        status, answer = self.http("POST", "/api/law", {"law": wrong_effector})
        self.assertEqual(status, 200)
        self.assertIn("neither matches", answer["error"])
        # Still serving.
        status, directory = self.http("GET", "/api/directory")
        self.assertEqual(status, 200)
        self.assertIn("dexter", directory["managers"])

    def test_b_the_boxes_list_dexters_resources_filtered_by_type(self):
        self.open_page()
        for box, name in [
            ("potentials", "hooke"),
            ("potentials", "joint_centring"),
            ("feedback", "dexter/right_hand.position"),
            ("feedback", "dexter/right_arm.joints"),
            ("references", "dexter/stereo.red"),
            ("effectors", "dexter/right_arm"),
            ("effectors", "dexter/head"),
        ]:
            self.item(box, name)
        # Nothing but a potential can be chosen first.
        self.assertIn("illegal", self.classes("feedback", "dexter/right_arm.joints"))
        self.click_legal("potentials", "hooke")
        self.click_legal("feedback", "dexter/right_hand.position")
        # A reference of another type is refused, with the reason.
        self.click_legal("references", "dexter/stereo.red")
        self.wait(lambda b: "illegal" in self.classes("effectors", "dexter/head"), "the head stayed legal")
        why = self.browser.find_element(By.CSS_SELECTOR, "#box-effectors .why")

        def refused(b):
            self.item("effectors", "dexter/head").click()
            return "neither matches" in why.text

        self.wait(refused, f"no reason shown: {why.text!r}")
        self.assertIn("dexter/head", why.text)
        self.assertNotIn("selected", self.classes("effectors", "dexter/head"))
        self.assertTrue(self.browser.find_element(By.ID, "add").get_attribute("disabled"))

    def run_law(self, name):
        field = self.browser.find_element(By.ID, "law-name")
        field.clear()
        field.send_keys(name)
        self.browser.find_element(By.ID, "run").click()
        card = self.law_card(f"cb/dexter/law/{name}")
        phase = card.find_element(By.CSS_SELECTOR, ".phase")
        self.wait(lambda b: phase.text == "quiescent", f"law {name} is {phase.text}", timeout=60)
        return card

    def test_c_the_readme_reach_law_built_by_clicks_runs_until_quiescent(self):
        self.stop_all()
        self.open_page()
        self.browser.find_element(By.ID, "clear").click()
        # As in the README, the head first looks where the ball is: a set-point made here.
        self.click_legal("potentials", "hooke")
        self.click_legal("feedback", "dexter/head.joints")
        serve = self.browser.find_element(By.ID, "ref-serve")
        self.wait(lambda b: serve.is_enabled(), "New set-point stayed disabled")
        for field, text in [("ref-name", "look"), ("ref-value", "-0.35, 0.95")]:
            self.browser.find_element(By.ID, field).clear()
            self.browser.find_element(By.ID, field).send_keys(text)
        serve.click()
        self.click_legal("references", "dexter/look")
        self.click_legal("effectors", "dexter/head")
        self.browser.find_element(By.ID, "add").click()
        self.run_law("look")
        self.browser.find_element(By.ID, "clear").click()
        self.add("hooke", "dexter/right_hand.position", "dexter/stereo.red", "dexter/right_arm")
        self.add("joint_centring", "dexter/right_arm.joints", None, "dexter/right_arm")
        text = self.browser.find_element(By.ID, "draft-text")
        expected = (
            "joint_centring(dexter/right_arm.joints, dexter/right_arm) <| "
            "hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)"
        )
        self.wait(lambda b: text.text == expected, f"the law reads {text.text!r}")
        card = self.run_law("reach")
        state = card.find_element(By.CSS_SELECTOR, ".state").text
        self.assertTrue(state.startswith("state 1"), state)
        phi = self.browser.execute_script(
            "return state.laws.get(arguments[0]).data[1].filter(v => v !== null)", REACH
        )
        self.assertGreater(len(phi), 3, phi)
        self.assertLess(phi[-1], phi[0] / 10, f"phi did not fall: {phi[0]} .. {phi[-1]}")
        self.assertEqual(len(card.find_elements(By.CSS_SELECTOR, ".plot canvas")), 1)
        # The robot's view shows the hand at the ball, and both cameras seeing it.
        self.wait(
            lambda b: b.execute_script(
                """const latest = view.robots.get("cb/dexter/robot/dexter");
                if (!latest) return false;
                const ball = latest.scene.bodies.find(b => b.kind === "object" && b.colour[0] > 0.5 && b.colour[2] < 0.5);
                return latest.scene.links.some(l => {
                  const p = l.points[l.points.length - 1];
                  return Math.hypot(p[0] - ball.centre[0], p[1] - ball.centre[1], p[2] - ball.centre[2]) < 0.06;
                });"""
            ),
            "the view does not show a hand at the red ball",
        )
        for camera in ["left_camera", "right_camera"]:
            canvas = self.browser.find_element(By.CSS_SELECTOR, f'#cameras canvas[data-camera="{camera}"]')
            self.assertIn("red", canvas.get_attribute("data-sees").split(","))
        self.browser.save_screenshot(os.path.join(SHOTS, "control.png"))

        # Change the running law: remove its inferior controller.
        rows = card.find_elements(By.CSS_SELECTOR, "table.controllers tbody tr")
        self.assertEqual(len(rows), 2)
        rows[1].find_element(By.CSS_SELECTOR, 'button[title="remove"]').click()
        law_text = card.find_element(By.CSS_SELECTOR, ".law-text")
        self.wait(
            lambda b: law_text.text == "hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)",
            f"the law was not changed: {law_text.text!r}",
        )
        # A second law of the same name is refused with the reason.
        self.browser.find_element(By.ID, "run").click()
        error = self.browser.find_element(By.ID, "run-error")
        self.wait(lambda b: "already runs" in error.text, f"no refusal shown: {error.text!r}")

        card.find_element(By.CSS_SELECTOR, "button.stop").click()
        self.wait(
            lambda b: "ended" in card.get_attribute("class").split(), "the law's card did not end"
        )
        self.assertNotIn(REACH, self.http("GET", "/api/directory")[1]["laws"])
        self.stop_all()

    def test_d_a_schema_built_in_the_form_learns_and_is_stored(self):
        self.open_page()
        self.browser.find_element(By.CSS_SELECTOR, 'nav .tab[data-tab="schemas"]').click()
        self.wait(
            lambda b: b.find_element(By.ID, "tab-schemas").is_displayed(), "the Schemas tab did not open"
        )

        def tick(box, value):
            self.wait(
                lambda b: b.find_element(By.CSS_SELECTOR, f'#{box} input[value="{value}"]'),
                f"{value} is not offered in {box}",
            ).click()

        for field, text in [("sch-name", "centre_head"), ("sch-goals", "1"), ("sch-episodes", "5"), ("sch-seeds", "1"), ("sch-depth", "1")]:
            self.browser.find_element(By.ID, field).clear()
            self.browser.find_element(By.ID, field).send_keys(text)
        tick("sch-resources", "head.joints")
        tick("sch-resources", "head")
        tick("sch-potentials", "joint_centring")
        spec = json.loads(self.browser.find_element(By.ID, "sch-spec").get_attribute("value"))
        self.assertEqual(
            spec["assemble"],
            {"resources": ["head", "head.joints"], "potentials": ["joint_centring"], "depth": 1},
        )

        # A spec the learner refuses: the reason is shown, nothing is learned.
        text = self.browser.find_element(By.ID, "sch-spec")
        good = text.get_attribute("value")
        text.clear()
        text.send_keys(json.dumps({**spec, "goals": ["11"]}))
        self.browser.find_element(By.ID, "sch-learn").click()
        error = self.browser.find_element(By.ID, "sch-error")
        self.wait(lambda b: "goal" in error.text, f"no refusal shown: {error.text!r}")
        text.clear()
        text.send_keys("{not json")
        self.browser.find_element(By.ID, "sch-learn").click()
        self.wait(lambda b: "not JSON" in error.text, f"no refusal shown: {error.text!r}")
        self.browser.find_element(By.ID, "sch-reset").click()
        self.assertEqual(json.loads(text.get_attribute("value")), json.loads(good))

        self.browser.find_element(By.ID, "sch-learn").click()
        progress = self.until_done("sch-progress", 120)
        self.assertIn("saved centre_head", progress.text)
        points = self.browser.execute_script("return schemas.run.data[1].length")
        self.assertEqual(points, 5)
        self.assertTrue(os.path.exists(os.path.join(self.store.name, "centre_head.schema.json")))
        self.choose_schema("dexter/centre_head")
        graph = self.browser.find_element(By.ID, "detail-graph")
        self.wait(
            lambda b: b.execute_script("return arguments[0].complete && arguments[0].naturalWidth", graph),
            "the policy graph did not load",
        )
        facts = self.browser.find_element(By.ID, "detail-facts").text
        self.assertIn("joint_centring(dexter/head.joints, dexter/head)", facts)
        # Its greedy policy, run on fresh episodes through the learner.
        episodes = self.browser.find_element(By.ID, "eval-episodes")
        episodes.clear()
        episodes.send_keys("3")
        self.browser.find_element(By.ID, "eval-go").click()
        trial = self.until_done("eval-progress", 120)
        self.assertRegex(trial.text, r"^reached its goal in [0-3] of 3 fresh episodes$")
        status, answer = self.http("POST", "/api/schemas/dexter/centre_head/evaluate", {"episodes": 0})
        self.assertEqual(status, 422)
        self.assertIn("1 to 1000 episodes", answer["error"])
        status, answer = self.http("POST", "/api/schemas/dexter/nothing/evaluate", {"episodes": 3})
        self.assertEqual(status, 404)

        # A spec to start from: a shipped one, a file of the user's, and a file that is no spec.
        Select(self.browser.find_element(By.ID, "sch-shipped")).select_by_value("searchtrack")
        spec_text = self.browser.find_element(By.ID, "sch-spec")
        self.wait(
            lambda b: json.loads(spec_text.get_attribute("value")).get("name") == "searchtrack",
            "the shipped spec did not load",
        )
        with tempfile.TemporaryDirectory() as files:
            good = os.path.join(files, "glance.toml")
            with open(good, "w") as f:
                f.write('name = "glance"\nrobot = "dexter"\ngoals = ["1"]\n'
                        '[assemble]\nresources = ["head", "head.joints"]\npotentials = ["joint_centring"]\n')
            self.browser.find_element(By.ID, "sch-file").send_keys(good)
            self.wait(
                lambda b: json.loads(spec_text.get_attribute("value")).get("name") == "glance",
                "the spec file did not load",
            )
            self.assertEqual(self.browser.find_element(By.ID, "sch-name").get_attribute("value"), "glance")
            bad = os.path.join(files, "typo.toml")
            with open(bad, "w") as f:
                f.write('name = "typo"\nrobot = "dexter"\ngoalz = ["1"]\n')
            self.browser.find_element(By.ID, "sch-file").send_keys(bad)
            load_error = self.browser.find_element(By.ID, "sch-load-error")
            self.wait(lambda b: "typo.toml: not a schema spec" in load_error.text, f"no refusal: {load_error.text!r}")
        status, answer = self.http("POST", "/api/specs/read", {"text": "name = 1"})
        self.assertEqual(status, 422)
        self.browser.save_screenshot(os.path.join(SHOTS, "schemas.png"))

    def test_e_a_sequence_moves_on_at_each_quiescence(self):
        self.stop_all()
        status, _ = self.http(
            "POST", "/api/references", {"name": "look", "like": "dexter/head.joints", "value": [-0.35, 0.95]}
        )
        self.assertIn(status, (200, 409))
        status, answer = self.http("POST", "/api/sequences", {"name": "two words", "laws": ["x"]})
        self.assertEqual(status, 422)
        status, answer = self.http("DELETE", "/api/sequences/nothing")
        self.assertEqual(status, 404)
        self.open_page()
        self.browser.find_element(By.CSS_SELECTOR, 'nav .tab[data-tab="sequence"]').click()
        area = self.browser.find_element(By.ID, "seq-laws")
        error = self.browser.find_element(By.ID, "seq-error")
        area.send_keys("hooke(")
        self.browser.find_element(By.ID, "seq-run").click()
        self.wait(lambda b: error.text.startswith("law 1:"), f"no refusal shown: {error.text!r}")
        steps = [
            "joint_centring(dexter/right_arm.joints, dexter/right_arm)",
            "hooke(dexter/head.joints, dexter/look, dexter/head)",
            "hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)",
        ]
        area.clear()
        area.send_keys("\n".join(steps))
        self.browser.find_element(By.ID, "seq-run").click()
        phase = self.browser.find_element(By.ID, "seq-phase")
        self.wait(
            lambda b: phase.get_attribute("data-phase") in ("done", "failed"),
            f"the sequence did not end: {phase.text!r}",
            timeout=90,
        )
        self.assertEqual(phase.get_attribute("data-phase"), "done", phase.text)
        log = [li.text for li in self.browser.find_elements(By.CSS_SELECTOR, "#seq-log li")]
        self.assertEqual(len(log), 3, log)
        for k, line in enumerate(log, 1):
            self.assertTrue(line.startswith(f"step {k} quiescent"), line)
        self.assertTrue(log[0].endswith("→ step 2"), log[0])
        self.assertTrue(log[2].endswith("→ the end"), log[2])
        self.browser.save_screenshot(os.path.join(SHOTS, "sequence.png"))
        # Each step's law was stopped when the sequence moved on.
        self.wait(
            lambda b: not any(u.startswith("cb/dexter/law/seq.") for u in self.http("GET", "/api/directory")[1]["laws"]),
            "a step's law is still running",
        )
        status, _ = self.http("DELETE", "/api/references/dexter/look")
        self.assertEqual(status, 200)

    def test_f_a_stored_schema_is_transferred_to_another_robot(self):
        # The schema learned in test_d, or learned here if this test runs alone.
        if not os.path.exists(os.path.join(self.store.name, "centre_head.schema.json")):
            spec = {
                "name": "centre_head",
                "robot": "dexter",
                "goals": ["1"],
                "assemble": {"resources": ["head", "head.joints"], "potentials": ["joint_centring"], "depth": 1},
                "learning": {"episodes": 3, "seeds": 1},
            }
            status, _ = self.http("POST", "/api/learn", {"node": "dexter", "run": "t", "spec": spec, "direct": True})
            self.assertEqual(status, 200)
            deadline = time.time() + 60
            while not os.path.exists(os.path.join(self.store.name, "centre_head.schema.json")):
                self.assertLess(time.time(), deadline, "the schema was not learned")
                time.sleep(0.2)
        status, answer = self.http("POST", "/api/schemas/dexter/centre_head/transfer", {"new_name": "centre_head", "map": []})
        self.assertEqual(status, 409)
        status, answer = self.http("POST", "/api/schemas/dexter/nothing/transfer", {"new_name": "x"})
        self.assertEqual(status, 404)
        status, answer = self.http(
            "POST", "/api/schemas/dexter/centre_head/transfer", {"new_name": "x", "map": ["dexter/head"]}
        )
        self.assertEqual(status, 422)
        self.assertIn("FROM=TO", answer["error"])

        self.open_page()
        self.browser.find_element(By.CSS_SELECTOR, 'nav .tab[data-tab="schemas"]').click()
        self.choose_schema("dexter/centre_head")
        for resource, substitute in [("dexter/head", "ubot5/head"), ("dexter/head.joints", "ubot5/head.joints")]:
            select = self.wait(
                lambda b: b.find_element(By.CSS_SELECTOR, f'#transfer-map select[data-from="{resource}"]'),
                f"no choice for {resource}",
            )
            self.wait(
                lambda b: select.find_elements(By.CSS_SELECTOR, f'option[value="{substitute}"]'),
                f"{substitute} is not offered for {resource}",
            )
            Select(select).select_by_value(substitute)
        name = self.browser.find_element(By.ID, "transfer-name")
        name.clear()
        name.send_keys("centre_head_ubot5")
        self.browser.find_element(By.ID, "transfer-go").click()
        done = self.browser.find_element(By.ID, "transfer-done")
        self.wait(lambda b: done.text == "saved centre_head_ubot5", f"not transferred: {done.text!r}")
        self.assertTrue(os.path.exists(os.path.join(self.store.name, "centre_head_ubot5.schema.json")))
        self.choose_schema("dexter/centre_head_ubot5")
        facts = self.browser.find_element(By.ID, "detail-facts")
        self.wait(
            lambda b: "joint_centring(ubot5/head.joints, ubot5/head)" in facts.text,
            f"the transferred schema reads {facts.text!r}",
        )
        # Transferring again under the same name is refused, with the reason shown.
        name = self.browser.find_element(By.ID, "transfer-name")
        name.clear()
        name.send_keys("centre_head")
        self.browser.find_element(By.ID, "transfer-go").click()
        error = self.browser.find_element(By.ID, "transfer-error")
        self.wait(lambda b: "already has a schema" in error.text, f"no refusal shown: {error.text!r}")

    def test_g_a_body_of_the_world_is_moved_from_the_page(self):
        self.open_page()
        bodies = "/api/robots/dexter/dexter/bodies"
        # The API refuses what it cannot do, and says why.
        status, answer = self.http("PUT", f"{bodies}/unicorn", {"position": [0.6, 0.0, 0.8]})
        self.assertEqual(status, 422, answer)
        self.assertIn("unicorn", answer["error"])
        self.assertIn("blue_block", answer["error"], "the refusal lists the bodies there are")
        status, answer = self.http("PUT", f"{bodies}/post", {"position": [0.6, 0.0]})
        self.assertEqual(status, 422, answer)
        status, answer = self.http("PUT", f"{bodies}/post", {"where": [0.6, 0.0, 0.8]})
        self.assertEqual(status, 400, answer)
        status, answer = self.http("PUT", "/api/robots/nowhere/nobody/bodies/post",
                                   {"position": [0.6, 0.0, 0.8]})
        self.assertEqual(status, 404, answer)

        # The page offers the scene's bodies; choosing one fills in where it is.
        dexter = "cb/dexter/robot/dexter"
        self.wait(lambda b: b.find_elements(By.CSS_SELECTOR, f'#robot-choice option[value="{dexter}"]'),
                  "dexter's scene is not shown")
        Select(self.browser.find_element(By.ID, "robot-choice")).select_by_value(dexter)

        def offered(b):
            names = [o.get_attribute("value") for o in b.find_elements(By.CSS_SELECTOR, "#move-body option")]
            return "post" in names and "red_ball" in names

        self.wait(offered, "the page does not offer the scene's bodies")
        Select(self.browser.find_element(By.ID, "move-body")).select_by_value("post")
        field = {a: self.browser.find_element(By.ID, f"move-{a}") for a in "xyz"}
        self.wait(lambda b: field["x"].get_attribute("value") == "0.950", "the post's x is not filled in")
        was = [float(field[a].get_attribute("value")) for a in "xyz"]
        field["y"].clear()
        field["y"].send_keys("-0.3")
        self.browser.find_element(By.ID, "move-go").click()
        self.wait(lambda b: b.find_element(By.ID, "move-done").text.startswith("post moved to (0.950, -0.300"),
                  "the move was not confirmed: " + self.browser.find_element(By.ID, "move-error").text)
        # A position that is not three numbers is refused on the page.
        field["z"].clear()
        self.browser.find_element(By.ID, "move-go").click()
        self.wait(lambda b: "three numbers" in b.find_element(By.ID, "move-error").text,
                  "an empty z was not refused")
        # Back where it was, for the tests after this one.
        status, answer = self.http("PUT", f"{bodies}/post", {"position": was})
        self.assertEqual(status, 200, answer)
        self.assertEqual(answer["moved"], "post")

    def test_y_the_page_follows_the_robot_restarting(self):
        self.stop_all()
        self.open_page()
        self.item("effectors", "dexter/right_arm")
        # The view shows whichever robot's picture came first (uBot-5's is served too): show
        # Dexter's, the robot that goes.
        dexter = "cb/dexter/robot/dexter"
        self.wait(
            lambda b: b.find_elements(By.CSS_SELECTOR, f'#robot-choice option[value="{dexter}"]'),
            "the view never offers dexter",
        )
        Select(self.browser.find_element(By.ID, "robot-choice")).select_by_value(dexter)
        type(self).sim.kill()
        robot_time = self.browser.find_element(By.ID, "robot-time")
        self.wait(
            lambda b: not b.find_elements(By.CSS_SELECTOR, '#box-effectors li[data-name="dexter/right_arm"]'),
            "the boxes still list the robot that went",
        )
        self.wait(lambda b: "gone" in robot_time.text, f"the view says {robot_time.text!r}")
        type(self).sim = Process(
            [self.exe, "sim", "dexter", "--listen", self.endpoint, "--store", self.store.name], "serving dexter"
        )
        self.item("effectors", "dexter/right_arm")
        self.wait(lambda b: robot_time.text.startswith("t "), f"the view says {robot_time.text!r}", timeout=30)
        self.assertEqual(self.browser.find_element(By.ID, "connection").text, "connected")

    def test_z_the_page_reconnects_when_the_console_restarts(self):
        self.open_page()
        port = self.url.rstrip("/").rsplit(":", 1)[1]
        type(self).console.kill()
        badge = self.browser.find_element(By.ID, "connection")
        self.wait(lambda b: "reconnecting" in badge.text, f"the page says {badge.text!r}")
        type(self).console = start_console(self.exe, [self.endpoint, self.ubot_endpoint], port)
        self.wait(lambda b: badge.text == "connected", f"the page says {badge.text!r}", timeout=30)
        self.item("effectors", "dexter/right_arm")


if __name__ == "__main__":
    unittest.main()
