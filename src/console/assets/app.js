// The controlbasis console: the paper's control-basis GUI (figure 3: the Control tab, with a
// view of the robot, and the Sequence tab) and its schema GUI (figure 5: the Schemas tab).
//
// The directory, the laws' statuses, learning runs, robot scenes and sequences arrive as
// server-sent events from /api/events; the boxes are filled by /api/options from the choices
// made (the server type-checks, the page only shows); laws are started, changed and stopped
// through /api/laws, schemas learned, run and transferred through /api/learn and
// /api/schemas, sequences run through /api/sequences. Nothing here is trusted by
// the server: it checks every request again.
"use strict";

const state = {
  directory: null,
  // The choices made in the four boxes (names, or null).
  choice: { potential: null, feedback: null, reference: null, effector: null },
  needsReference: null,
  takesReference: null,
  // The controllers of the law being built, most superior first.
  draft: [],
  // Each law seen: uri -> { card, status, plot, data, key, ended }.
  laws: new Map(),
};

const $ = (selector, root = document) => root.querySelector(selector);

function el(tag, attributes = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attributes)) {
    if (k === "class") e.className = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (v !== null && v !== undefined && v !== false) e.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children) {
    if (c !== null && c !== undefined) e.append(c);
  }
  return e;
}

async function api(method, path, body) {
  const init = { method, headers: {} };
  // Every write is JSON (the server refuses any other, see json_only).
  if (method !== "GET") init.headers["content-type"] = "application/json";
  if (body !== undefined) init.body = JSON.stringify(body);
  let response;
  try {
    response = await fetch(path, init);
  } catch (e) {
    throw new Error("the console's server does not answer (is `cb console` still running?)");
  }
  let value = null;
  try {
    value = await response.json();
  } catch (e) {
    throw new Error(`the server answered ${response.status} without JSON`);
  }
  if (!response.ok) throw new Error(value && value.error ? value.error : `error ${response.status}`);
  return value;
}

// ---- The connection -------------------------------------------------------------------------

function connect() {
  const events = new EventSource("/api/events");
  const badge = $("#connection");
  events.addEventListener("open", () => {
    badge.textContent = "connected";
    badge.className = "connection ok";
  });
  events.addEventListener("error", () => {
    // EventSource reconnects by itself; say so until it does.
    badge.textContent = "connection lost; reconnecting…";
    badge.className = "connection lost";
  });
  events.addEventListener("directory", (e) => {
    state.directory = JSON.parse(e.data);
    const error = $("#network-error");
    error.hidden = !state.directory.error;
    error.textContent = state.directory.error || "";
    refreshBoxes();
    refreshLaws();
    fillForm();
    markGoneRobots();
  });
  events.addEventListener("sequence", (e) => showSequence(JSON.parse(e.data)));
  events.addEventListener("scene", (e) => {
    const { uri, time, scene } = JSON.parse(e.data);
    // A picture read just before its robot went arrives after the directory says so: the
    // view keeps saying gone.
    if (state.directory && !state.directory.robots.includes(uri)) return;
    showScene(uri, time, scene);
  });
  events.addEventListener("learning", (e) => {
    const { uri, state: run } = JSON.parse(e.data);
    schemas.events += 1;
    schemas.latest.set(uri, { run, at: schemas.events });
    showLearning(uri, run);
    showEvaluation(uri, run);
  });
  events.addEventListener("status", (e) => {
    const { uri, status, samples } = JSON.parse(e.data);
    showStatus(uri, status, samples);
  });
}

// ---- The four boxes -------------------------------------------------------------------------

const BOXES = [
  ["potentials", "potential"],
  ["feedback", "feedback"],
  ["references", "reference"],
  ["effectors", "effector"],
];

let refreshing = null;

async function refreshBoxes() {
  // One request at a time; a click during one asks for another after it.
  if (refreshing) {
    refreshing.again = true;
    return;
  }
  refreshing = { again: false };
  try {
    const { potential, feedback, reference } = state.choice;
    let boxes;
    try {
      boxes = await api("POST", "/api/options", { potential, feedback, reference });
    } catch (e) {
      // A choice that went away (its robot stopped): start the choices again.
      state.choice = { potential: null, feedback: null, reference: null, effector: null };
      boxes = await api("POST", "/api/options", {});
    }
    state.needsReference = boxes.needs_reference;
    state.takesReference = boxes.takes_reference;
    for (const [box, slot] of BOXES) renderBox(box, slot, boxes[box]);
    updateAdd();
  } catch (e) {
    for (const [box] of BOXES) $(`#box-${box} .why`).textContent = e.message;
  } finally {
    const again = refreshing.again;
    refreshing = null;
    if (again) refreshBoxes();
  }
}

function renderBox(box, slot, items) {
  const list = $(`#box-${box} ul`);
  const why = $(`#box-${box} .why`);
  // A chosen entry that is no longer legal is unchosen.
  const chosen = state.choice[slot];
  if (chosen && !items.some((i) => i.name === chosen && i.legal)) {
    state.choice[slot] = null;
  }
  // Unchanged entries are left as they are (no flicker, no lost hover).
  const rendered = JSON.stringify([items, state.choice[slot]]);
  if (list.dataset.rendered === rendered) return;
  list.dataset.rendered = rendered;
  list.replaceChildren(
    ...items.map((item) => {
      const selected = state.choice[slot] === item.name;
      const li = el(
        "li",
        {
          class: `${item.legal ? "legal" : "illegal"}${selected ? " selected" : ""}`,
          "data-name": item.name,
          "aria-disabled": item.legal ? null : "true",
          title: item.reason || item.type,
          onclick: () => choose(box, slot, item),
        },
        el("span", { class: "name" }, item.name),
        el("span", { class: "type" }, item.type),
      );
      if (!item.legal) li.append(el("span", { class: "reason" }, item.reason));
      return li;
    }),
  );
  if (items.length === 0) {
    list.append(el("li", { class: "empty" }, "none served"));
  }
  if (!why.dataset.sticky) why.textContent = "";
}

function choose(box, slot, item) {
  const why = $(`#box-${box} .why`);
  if (!item.legal) {
    why.textContent = `${item.name}: ${item.reason}`;
    why.dataset.sticky = "1";
    return;
  }
  delete why.dataset.sticky;
  why.textContent = "";
  const order = BOXES.map(([, s]) => s);
  const unchoosing = state.choice[slot] === item.name;
  state.choice[slot] = unchoosing ? null : item.name;
  // Later choices depend on this one.
  for (const later of order.slice(order.indexOf(slot) + 1)) state.choice[later] = null;
  for (const [b] of BOXES) delete $(`#box-${b} .why`).dataset.sticky;
  refreshBoxes();
}

function updateSetPoint() {
  const feedback = state.choice.feedback;
  const resource =
    feedback && state.directory && state.directory.resources.find((r) => r.name === feedback);
  const usable = Boolean(resource && state.takesReference);
  $("#ref-serve").disabled = !usable;
  $("#ref-hint").textContent = usable
    ? `a set-point of ${resource.type}, served on ${feedback.split("/")[0]}`
    : "a set-point takes the type of the chosen feedback sensor";
}

$("#new-reference").addEventListener("submit", async (e) => {
  e.preventDefault();
  const error = $("#ref-error");
  const name = $("#ref-name").value.trim();
  const text = $("#ref-value").value.trim();
  const value = text === "" ? [] : text.split(/[\s,]+/).map(Number);
  if (!/^[A-Za-z0-9_.-]{1,64}$/.test(name)) {
    error.textContent = "a set-point's name is 1 to 64 letters, digits, `_`, `-` or `.`";
    return;
  }
  if (value.length === 0 || value.some((v) => !Number.isFinite(v))) {
    error.textContent = "the values are numbers separated by commas";
    return;
  }
  error.textContent = "";
  try {
    await api("POST", "/api/references", { name, like: state.choice.feedback, value });
  } catch (err) {
    error.textContent = err.message;
  }
});

function updateAdd() {
  updateSetPoint();
  const c = state.choice;
  const ready =
    c.potential && c.feedback && c.effector && (state.needsReference ? c.reference : true);
  $("#add").disabled = !ready;
  $("#add-hint").textContent = ready
    ? `add ${controllerText(current())} at priority ${state.draft.length}`
    : "choose a potential, a feedback sensor, a reference if it takes one, and an effector";
}

function current() {
  const c = state.choice;
  const spec = { potential: c.potential, feedback: c.feedback, effector: c.effector };
  if (state.takesReference && c.reference) spec.reference = c.reference;
  return spec;
}

function controllerText(c) {
  const args = [c.feedback, c.reference, c.effector].filter((a) => a);
  return `${c.potential}(${args.join(", ")})`;
}

// ---- The law being built ---------------------------------------------------------------------

async function renderDraft() {
  const list = $("#draft");
  list.replaceChildren(
    ...state.draft.map((c, i) =>
      el(
        "li",
        { "data-priority": i },
        el("span", { class: "controller" }, controllerText(c)),
        el("button", { class: "small", title: "remove", onclick: () => removeFromDraft(i) }, "✕"),
      ),
    ),
  );
  $("#run").disabled = state.draft.length === 0;
  const text = $("#draft-text");
  const error = $("#draft-error");
  if (state.draft.length === 0) {
    text.textContent = "";
    error.textContent = "";
    return;
  }
  try {
    const checked = await api("POST", "/api/law", { law: { controllers: state.draft } });
    text.textContent = checked.text;
    error.textContent = checked.error || "";
  } catch (e) {
    error.textContent = e.message;
  }
}

function removeFromDraft(index) {
  state.draft.splice(index, 1);
  renderDraft();
  updateAdd();
}

$("#add").addEventListener("click", () => {
  state.draft.push(current());
  state.choice = { potential: null, feedback: null, reference: null, effector: null };
  renderDraft();
  refreshBoxes();
});

$("#clear").addEventListener("click", () => {
  state.draft = [];
  $("#run-error").textContent = "";
  renderDraft();
  updateAdd();
});

$("#run").addEventListener("click", async () => {
  const name = $("#law-name").value.trim();
  const error = $("#run-error");
  if (!/^[A-Za-z0-9_.-]{1,64}$/.test(name)) {
    error.textContent = "a law's name is 1 to 64 letters, digits, `_`, `-` or `.`";
    return;
  }
  error.textContent = "";
  $("#run").disabled = true;
  try {
    const started = await api("POST", "/api/laws", {
      name,
      law: { controllers: state.draft },
    });
    showStatus(started.uri, started.status);
  } catch (e) {
    error.textContent = e.message;
  } finally {
    $("#run").disabled = state.draft.length === 0;
  }
});

// ---- Running laws ---------------------------------------------------------------------------

function refreshLaws() {
  const running = new Set(state.directory.laws);
  for (const uri of running) {
    if (!state.laws.has(uri)) showStatus(uri, null);
  }
  for (const [uri, law] of state.laws) {
    const ended = !running.has(uri);
    if (ended !== law.ended) {
      law.ended = ended;
      law.card.classList.toggle("ended", ended);
      if (ended) $(".phase", law.card).textContent = endedPhase(law.status);
      for (const b of law.card.querySelectorAll("button.live")) b.disabled = ended;
    }
  }
  $("#no-laws").hidden = state.laws.size > 0;
}

function endedPhase(status) {
  const phase = status ? status.phase : "unknown";
  return phase === "stopped" || phase === "failed" ? phase : `ended (${phase})`;
}

function lawCard(uri) {
  const [, node, , name] = uri.split("/");
  const card = el(
    "article",
    { class: "law", "data-uri": uri },
    el(
      "header",
      {},
      el("span", { class: "uri" }, uri),
      el("span", { class: "phase" }, "starting"),
      el("span", { class: "state" }, ""),
      el("button", { class: "live stop", onclick: () => stopLaw(node, name, card) }, "Stop"),
      el(
        "button",
        { class: "dismiss", title: "forget this card", onclick: () => dismiss(uri) },
        "✕",
      ),
    ),
    el("pre", { class: "law-text" }, ""),
    el("p", { class: "error" }, ""),
    el(
      "table",
      { class: "controllers" },
      el(
        "thead",
        {},
        el(
          "tr",
          {},
          ...["priority", "controller", "φ", "dφ/dt", "predicate", ""].map((h) => el("th", {}, h)),
        ),
      ),
      el("tbody"),
    ),
    el("div", { class: "plot" }),
  );
  $("#laws").prepend(card);
  return card;
}

function dismiss(uri) {
  const law = state.laws.get(uri);
  if (!law) return;
  if (law.plot) law.plot.destroy();
  law.card.remove();
  state.laws.delete(uri);
  $("#no-laws").hidden = state.laws.size > 0;
}

function showStatus(uri, status, samples = []) {
  let law = state.laws.get(uri);
  if (!law) {
    law = { card: lawCard(uri), status: null, plot: null, data: null, key: null, ended: false };
    state.laws.set(uri, law);
    $("#no-laws").hidden = true;
  }
  if (!status) return;
  law.status = status;
  const card = law.card;
  $(".phase", card).textContent = law.ended ? endedPhase(status) : status.phase;
  $(".phase", card).dataset.phase = status.phase;
  $(".state", card).textContent = `state ${status.state}`;
  $(".law-text", card).textContent = status.text;
  const problems = [status.error, ...(status.removed || []).map((r) => `removed: ${r}`)];
  $(".error", card).textContent = problems.filter((p) => p).join("; ");
  const entries = status.law.controllers;
  const key = entries.map(controllerText).join(" | ");
  const rows = $("table.controllers tbody", card);
  if (law.key !== key) {
    law.key = key;
    rows.replaceChildren(
      ...entries.map((c, i) =>
        el(
          "tr",
          { "data-priority": i },
          el("td", {}, String(i)),
          el("td", { class: "controller" }, controllerText(c)),
          el("td", { class: "phi" }, "-"),
          el("td", { class: "phidot" }, "-"),
          el("td", { class: "predicate" }, "X"),
          el(
            "td",
            { class: "actions" },
            el("button", { class: "live small", title: "raise priority", onclick: () => reorder(uri, i, -1) }, "↑"),
            el("button", { class: "live small", title: "lower priority", onclick: () => reorder(uri, i, 1) }, "↓"),
            el("button", { class: "live small", title: "remove", onclick: () => reorder(uri, i, 0) }, "✕"),
          ),
        ),
      ),
    );
    newPlot(law, entries);
  }
  status.controllers.forEach((report, i) => {
    const row = rows.children[i];
    if (!row) return;
    $(".phi", row).textContent = report.phi === null ? "-" : report.phi.toExponential(3);
    $(".phidot", row).textContent = report.phidot.toExponential(2);
    $(".predicate", row).textContent = report.predicate;
  });
  if (samples.length > 0) plotSamples(law, samples);
  else if (status.controllers.length > 0) {
    plotSamples(law, [[status.time, status.controllers.map((c) => c.phi)]]);
  }
}

const WINDOW = 2000;
const COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"];

function newPlot(law, entries) {
  if (law.plot) law.plot.destroy();
  const target = $(".plot", law.card);
  target.replaceChildren();
  law.data = [[], ...entries.map(() => [])];
  const options = {
    width: Math.max(300, Math.min(720, (target.clientWidth || 640) - 10)),
    height: 220,
    title: "φ per controller",
    scales: { x: { time: false }, y: { distr: 3 } },
    legend: { live: false },
    axes: [
      { label: "robot time (s)" },
      { label: "φ", size: 70, values: (u, ticks) => ticks.map((v) => (v === null ? "" : v.toExponential(0))) },
    ],
    series: [
      { label: "t" },
      ...entries.map((c, i) => ({
        label: `${i}: ${c.potential}`,
        stroke: COLOURS[i % COLOURS.length],
        width: 2,
        spanGaps: false,
      })),
    ],
  };
  law.plot = new uPlot(options, law.data, target);
}

// Appends samples `[t, [phi per controller]]` to a law's plot.
function plotSamples(law, samples) {
  const data = law.data;
  const t = data[0];
  for (const [time, phis] of samples) {
    if (t.length > 0 && time < t[t.length - 1]) {
      // The robot's clock went back (it restarted): start the plot again.
      for (const series of data) series.length = 0;
    }
    if (t.length > 0 && time === t[t.length - 1]) continue;
    t.push(time);
    for (let i = 1; i < data.length; i++) {
      const phi = phis[i - 1];
      // A log scale: an exact zero is drawn at the floor; `-` (no stimulus) is a gap.
      data[i].push(phi === null || phi === undefined ? null : Math.max(phi, 1e-12));
    }
  }
  if (t.length > WINDOW) for (const series of data) series.splice(0, series.length - WINDOW);
  law.plot.setData(data);
}

async function reorder(uri, index, move) {
  const law = state.laws.get(uri);
  if (!law || !law.status) return;
  const controllers = law.status.law.controllers.slice();
  if (move === 0) {
    controllers.splice(index, 1);
  } else {
    const other = index + move;
    if (other < 0 || other >= controllers.length) return;
    [controllers[index], controllers[other]] = [controllers[other], controllers[index]];
  }
  const [, node, , name] = uri.split("/");
  const error = $(".error", law.card);
  if (controllers.length === 0) {
    error.textContent = "a law needs a controller: stop it instead";
    return;
  }
  try {
    await api("PUT", `/api/laws/${encodeURIComponent(node)}/${encodeURIComponent(name)}`, {
      law: { ...law.status.law, controllers },
    });
  } catch (e) {
    error.textContent = e.message;
  }
}

async function stopLaw(node, name, card) {
  try {
    await api("DELETE", `/api/laws/${encodeURIComponent(node)}/${encodeURIComponent(name)}`);
  } catch (e) {
    $(".error", card).textContent = e.message;
  }
}


// ---- Tabs -----------------------------------------------------------------------------------

for (const tab of document.querySelectorAll("nav .tab")) {
  tab.addEventListener("click", () => {
    for (const t of document.querySelectorAll("nav .tab")) t.classList.toggle("active", t === tab);
    for (const page of document.querySelectorAll("main .page")) {
      page.hidden = page.id !== `tab-${tab.dataset.tab}`;
    }
    if (tab.dataset.tab === "schemas") {
      loadSchemas();
      fillShipped();
    }
  });
}

// ---- Schemas (the paper's figure 5) ----------------------------------------------------------

const schemas = {
  // node -> the store's listing.
  stores: {},
  // The run being watched: { node, run, uri, plot, data }.
  run: null,
  // Each run's latest state, by URI, and when it came (`learning` events so far): a short run
  // can end before the request that started it has answered, so its states come before the
  // page knows to watch it.
  latest: new Map(),
  events: 0,
  // Whether the spec text was edited by hand (then the form no longer rewrites it).
  edited: false,
};

async function loadSchemas() {
  const error = $("#schema-list-error");
  try {
    schemas.stores = await api("GET", "/api/schemas");
    error.textContent = "";
  } catch (e) {
    error.textContent = e.message;
    return;
  }
  const list = $("#schema-list");
  const items = [];
  for (const [node, store] of Object.entries(schemas.stores)) {
    if (store.error) {
      items.push(el("li", { class: "unreadable" }, `${node}: ${store.error}`));
      continue;
    }
    for (const [name, entry] of Object.entries(store.schemas)) {
      const full = `${node}/${name}`;
      if (entry.unreadable) {
        items.push(el("li", { class: "unreadable", "data-name": full }, `${full}: ${entry.unreadable}`));
      } else {
        items.push(
          el("li", { class: "schema", "data-name": full, onclick: () => showSchema(node, name) }, full),
        );
      }
    }
  }
  list.replaceChildren(...items);
  $("#no-stores").hidden = Object.keys(schemas.stores).length > 0;
  fillForm();
}

function showSchema(node, name) {
  const entry = schemas.stores[node] && schemas.stores[node].schemas[name];
  if (!entry || !entry.schema) return;
  const schema = entry.schema;
  for (const li of document.querySelectorAll("#schema-list li")) {
    li.classList.toggle("selected", li.dataset.name === `${node}/${name}`);
  }
  $("#detail-title").textContent = `${node}/${name}`;
  const element = (e) => (e.kind === "schema" ? `schema ${e.name}` : controllerText(e.controller));
  const greedy = Object.entries(schema.table.values).map(([s, values]) => {
    const best = values.indexOf(Math.max(...values));
    return `${s} → ${schema.actions[best] ? schema.actions[best].name : "?"}`;
  });
  const p = schema.provenance || {};
  const facts = [
    ["state", schema.state.map(element).join(", ")],
    ["actions", schema.actions.map((a) => a.name).join(", ")],
    ["goals", schema.goals.join(", ")],
    ["greedy policy", greedy.join("; ")],
    ["learned", `on ${p.robot}, seed ${p.seed}, ${p.episodes} episodes`],
  ];
  $("#detail-facts").replaceChildren(
    ...facts.flatMap(([k, v]) => [el("dt", {}, k), el("dd", {}, v)]),
  );
  const graph = $("#detail-graph");
  const error = $("#detail-error");
  error.textContent = "";
  graph.hidden = false;
  graph.alt = `the policy graph of ${name}`;
  graph.onerror = () => {
    graph.hidden = true;
    error.textContent = `the policy graph of ${name} could not be drawn`;
  };
  graph.src = `/api/schemas/${encodeURIComponent(node)}/${encodeURIComponent(name)}/graph.svg?${Date.now()}`;
  showTransfer(node, name);
  $("#evaluate").hidden = false;
  $("#eval-progress").textContent = "";
  $("#eval-error").textContent = "";
}

$("#eval-go").addEventListener("click", async () => {
  const [node, name] = $("#transfer").dataset.schema.split("/");
  const episodes = Number($("#eval-episodes").value);
  const error = $("#eval-error");
  if (!Number.isInteger(episodes) || episodes < 1 || episodes > 1000) {
    error.textContent = "1 to 1000 episodes";
    return;
  }
  error.textContent = "";
  const since = schemas.events;
  try {
    const { uri } = await api(
      "POST",
      `/api/schemas/${encodeURIComponent(node)}/${encodeURIComponent(name)}/evaluate`,
      { episodes },
    );
    schemas.evaluation = uri;
    $("#eval-progress").textContent = `started ${uri}`;
    $("#eval-progress").dataset.phase = "evaluating";
    const seen = schemas.latest.get(uri);
    if (seen && seen.at > since) showEvaluation(uri, seen.run);
  } catch (e) {
    error.textContent = e.message;
  }
});

// An evaluation's progress: episodes run and goals reached.
function showEvaluation(uri, run) {
  if (schemas.evaluation !== uri || !run.evaluation) return;
  const e = run.evaluation;
  const progress = $("#eval-progress");
  progress.dataset.phase = run.phase;
  progress.textContent =
    run.phase === "done"
      ? `reached its goal in ${e.reached} of ${e.episodes} fresh episodes`
      : `${run.phase}: ${e.done} of ${e.episodes} episodes, the goal reached in ${e.reached}`;
  if (run.error) $("#eval-error").textContent = run.error;
}

async function showTransfer(node, name) {
  const box = $("#transfer");
  const error = $("#transfer-error");
  error.textContent = "";
  $("#transfer-done").textContent = "";
  $("#transfer-name").value = `${name}_2`;
  box.dataset.schema = `${node}/${name}`;
  let bindings;
  try {
    ({ bindings } = await api(
      "GET",
      `/api/schemas/${encodeURIComponent(node)}/${encodeURIComponent(name)}/bindings`,
    ));
  } catch (e) {
    box.hidden = false;
    $("#transfer-map").replaceChildren();
    error.textContent = e.message;
    return;
  }
  if (box.dataset.schema !== `${node}/${name}`) return;
  $("#transfer-map").replaceChildren(
    el("tr", {}, el("th", {}, "resource"), el("th", {}, "type"), el("th", {}, "becomes")),
    ...bindings.map((b) =>
      el(
        "tr",
        {},
        el("td", {}, el("code", {}, b.name)),
        el("td", {}, b.type || "(not served here)"),
        el(
          "td",
          {},
          el(
            "select",
            { "data-from": b.name },
            el("option", { value: "" }, "(unchanged)"),
            ...b.substitutes.map((n) => el("option", { value: n }, n)),
          ),
        ),
      ),
    ),
  );
  box.hidden = false;
}

$("#transfer-go").addEventListener("click", async () => {
  const [node, name] = $("#transfer").dataset.schema.split("/");
  const error = $("#transfer-error");
  const done = $("#transfer-done");
  const newName = $("#transfer-name").value.trim();
  if (!/^[A-Za-z0-9_.-]{1,64}$/.test(newName)) {
    error.textContent = "a schema's name is 1 to 64 letters, digits, `_`, `-` or `.`";
    return;
  }
  const map = [...document.querySelectorAll("#transfer-map select")]
    .filter((s) => s.value)
    .map((s) => `${s.dataset.from}=${s.value}`)
    .concat(
      $("#transfer-extra")
        .value.split(/[\s,]+/)
        .filter((p) => p),
    );
  error.textContent = "";
  done.textContent = "";
  try {
    const { saved } = await api(
      "POST",
      `/api/schemas/${encodeURIComponent(node)}/${encodeURIComponent(name)}/transfer`,
      { new_name: newName, map },
    );
    done.textContent = `saved ${saved.join(", ")}`;
    await loadSchemas();
  } catch (e) {
    error.textContent = e.message;
  }
});

// Fills a box of checkboxes with `names`, keeping what was ticked.
function checks(target, names) {
  const before = new Set([...target.querySelectorAll("input:checked")].map((i) => i.value));
  const rendered = JSON.stringify(names);
  if (target.dataset.rendered === rendered) return;
  target.dataset.rendered = rendered;
  target.replaceChildren(
    ...names.map((n) =>
      el(
        "label",
        {},
        el("input", { type: "checkbox", value: n, checked: before.has(n) ? true : null }),
        ` ${n}`,
      ),
    ),
  );
  if (names.length === 0) target.append(el("span", { class: "hint" }, "none"));
}

// Fills the form's choices from the directory and the stores.
function fillForm() {
  const dir = state.directory;
  if (!dir) return;
  const nodeSelect = $("#sch-node");
  const learners = dir.learners || [];
  const chosen = nodeSelect.value;
  if (nodeSelect.dataset.rendered !== JSON.stringify(learners)) {
    nodeSelect.dataset.rendered = JSON.stringify(learners);
    nodeSelect.replaceChildren(...learners.map((n) => el("option", { value: n }, n)));
    if (learners.includes(chosen)) nodeSelect.value = chosen;
  }
  const node = nodeSelect.value;
  const local = dir.resources
    .filter((r) => r.name.startsWith(`${node}/`))
    .map((r) => r.name.slice(node.length + 1));
  checks($("#sch-resources"), local);
  checks($("#sch-potentials"), dir.potentials.filter((p, i, all) => all.indexOf(p) === i));
  const store = schemas.stores[node];
  checks($("#sch-use"), store && store.schemas ? Object.keys(store.schemas) : []);
  if (!schemas.edited) $("#sch-spec").value = JSON.stringify(specFromForm(), null, 2);
}

function checked(id) {
  return [...document.querySelectorAll(`#${id} input:checked`)].map((i) => i.value);
}

function lines(id) {
  return $(`#${id}`)
    .value.split("\n")
    .map((l) => l.trim())
    .filter((l) => l);
}

function specFromForm() {
  const number = (id) => Number($(`#${id}`).value);
  const spec = {
    name: $("#sch-name").value.trim(),
    robot: $("#sch-robot").value,
    goals: $("#sch-goals")
      .value.split(/[\s,]+/)
      .filter((g) => g),
    learning: {
      algorithm: $("#sch-algorithm").value,
      alpha: number("sch-alpha"),
      episodes: number("sch-episodes"),
      seeds: number("sch-seeds"),
    },
  };
  const uses = checked("sch-use");
  if (uses.length) spec.schemas = uses;
  const stateLaws = lines("sch-state");
  if (stateLaws.length) spec.state = stateLaws;
  const actions = lines("sch-actions").map((l) => {
    const at = l.indexOf(":");
    return at < 0 ? { name: l, law: "" } : { name: l.slice(0, at).trim(), law: l.slice(at + 1).trim() };
  });
  if (actions.length) spec.actions = actions;
  const resources = checked("sch-resources");
  if (resources.length) {
    const potentials = checked("sch-potentials");
    spec.assemble = { resources, potentials: potentials.length ? potentials : ["hooke"], depth: number("sch-depth") };
  }
  return spec;
}

$("#schema-form").addEventListener("input", (e) => {
  if (e.target.id === "sch-spec") {
    schemas.edited = true;
    return;
  }
  if (e.target.id === "sch-node") fillForm();
  if (!schemas.edited) $("#sch-spec").value = JSON.stringify(specFromForm(), null, 2);
});

// Once the spec's text has the focus, it is the user's: the form no longer rewrites it.
$("#sch-spec").addEventListener("focus", () => {
  schemas.edited = true;
});

// A spec to start from: one the project ships, or a file of the user's (read by the server, so
// TOML reads as `cb learn --spec` reads it). It goes into the spec's text, which is then the
// user's.
function loadSpec(spec) {
  schemas.edited = true;
  $("#sch-spec").value = JSON.stringify(spec, null, 2);
  if (spec.name) $("#sch-name").value = spec.name;
  $("#sch-load-error").textContent = "";
}

let shippedSpecs = {};

async function fillShipped() {
  try {
    shippedSpecs = await api("GET", "/api/specs");
  } catch (e) {
    $("#sch-load-error").textContent = e.message;
    return;
  }
  $("#sch-shipped").replaceChildren(
    el("option", { value: "" }, "the form below"),
    ...Object.keys(shippedSpecs).map((n) => el("option", { value: n }, `${n} (shipped)`)),
  );
}

$("#sch-shipped").addEventListener("change", () => {
  const name = $("#sch-shipped").value;
  if (name && shippedSpecs[name]) loadSpec(shippedSpecs[name]);
  else $("#sch-reset").click();
});

$("#sch-file").addEventListener("change", async () => {
  const file = $("#sch-file").files[0];
  if (!file) return;
  if (file.size > 1 << 20) {
    $("#sch-load-error").textContent = `${file.name} is over 1 MiB: not a spec`;
    return;
  }
  try {
    loadSpec(await api("POST", "/api/specs/read", { text: await file.text() }));
  } catch (e) {
    $("#sch-load-error").textContent = `${file.name}: ${e.message}`;
  }
});

$("#sch-reset").addEventListener("click", () => {
  schemas.edited = false;
  $("#sch-spec").value = JSON.stringify(specFromForm(), null, 2);
});

$("#schema-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const error = $("#sch-error");
  let spec;
  try {
    spec = JSON.parse($("#sch-spec").value);
  } catch (err) {
    error.textContent = `the spec is not JSON: ${err.message}`;
    return;
  }
  if (!spec || typeof spec !== "object" || Array.isArray(spec)) {
    error.textContent = "the spec is a JSON object";
    return;
  }
  const node = $("#sch-node").value;
  if (!node) {
    error.textContent = "no learner is served: `cb sim dexter --store DIR` serves one";
    return;
  }
  const run = `${spec.name || "run"}-${Date.now() % 100000}`.replace(/[^A-Za-z0-9_.-]/g, "_").slice(0, 64);
  error.textContent = "";
  const since = schemas.events;
  try {
    const started = await api("POST", "/api/learn", { node, run, spec, direct: true });
    watchRun(node, run, started.uri, since);
  } catch (err) {
    error.textContent = err.message;
  }
});

$("#sch-stop").addEventListener("click", async () => {
  const r = schemas.run;
  if (!r) return;
  try {
    await api("POST", `/api/learn/${encodeURIComponent(r.node)}/${encodeURIComponent(r.run)}/stop`);
  } catch (err) {
    $("#sch-error").textContent = err.message;
  }
});

// Watches the run at `uri`, started once `since` learning events had come.
function watchRun(node, run, uri, since) {
  if (schemas.run && schemas.run.plot) schemas.run.plot.destroy();
  const target = $("#sch-curve");
  target.replaceChildren();
  const data = [[], []];
  const plot = new uPlot(
    {
      width: Math.max(320, Math.min(760, target.clientWidth || 640)),
      height: 220,
      title: "learning curve: greedy return after each episode",
      scales: { x: { time: false } },
      legend: { live: false },
      axes: [{ label: "episode" }, { label: "return", size: 60 }],
      series: [{ label: "episode" }, { label: "return", stroke: COLOURS[0], width: 2 }],
    },
    data,
    target,
  );
  schemas.run = { node, run, uri, plot, data, seed: null };
  $("#sch-stop").disabled = false;
  $("#sch-learn").disabled = true;
  $("#sch-progress").textContent = `started ${uri}`;
  const seen = schemas.latest.get(uri);
  if (seen && seen.at > since) showLearning(uri, seen.run);
}

function showLearning(uri, run) {
  const r = schemas.run;
  if (!r || r.uri !== uri) return;
  if (r.seed !== run.seed) {
    r.seed = run.seed;
    r.data[0].length = 0;
    r.data[1].length = 0;
  }
  r.data[0].splice(0, r.data[0].length, ...run.returns.map((_, i) => i + 1));
  r.data[1].splice(0, r.data[1].length, ...run.returns);
  r.plot.setData(r.data);
  const optimal = run.to_optimal.map((n) => (n === null ? "never" : n)).join(", ");
  let text = `${run.phase}: seed ${run.seed} (${run.seeds} in all), episode ${run.episode} of ${run.episodes}`;
  if (optimal) text += `; episodes until optimal: ${optimal}`;
  if (run.saved) text += `; saved ${run.saved}`;
  $("#sch-progress").textContent = text;
  $("#sch-progress").dataset.phase = run.phase;
  if (run.error) $("#sch-error").textContent = run.error;
  if (["done", "stopped", "failed"].includes(run.phase)) {
    $("#sch-stop").disabled = true;
    $("#sch-learn").disabled = false;
    loadSchemas();
  }
}

// ---- Sequences -------------------------------------------------------------------------------

const sequence = { name: null, logged: 0, steps: [] };

$("#seq-add-draft").addEventListener("click", () => {
  const text = $("#draft-text").textContent.trim();
  const error = $("#seq-error");
  if (!text) {
    error.textContent = "build a law in the Control tab first";
    return;
  }
  error.textContent = "";
  const area = $("#seq-laws");
  area.value = area.value.trim() ? `${area.value.trim()}\n${text}` : text;
});

$("#seq-run").addEventListener("click", async () => {
  const error = $("#seq-error");
  const laws = lines("seq-laws");
  const name = $("#seq-name").value.trim();
  const limit = Number($("#seq-limit").value);
  if (laws.length === 0) {
    error.textContent = "write at least one law, one per line";
    return;
  }
  if (!/^[A-Za-z0-9_.-]{1,60}$/.test(name)) {
    error.textContent = "a sequence's name is 1 to 60 letters, digits, `_`, `-` or `.`";
    return;
  }
  if (!(limit > 0 && limit <= 3600)) {
    error.textContent = "the step limit is seconds above zero, an hour at most";
    return;
  }
  error.textContent = "";
  try {
    const progress = await api("POST", "/api/sequences", { name, laws, step_limit: limit });
    sequence.name = name;
    sequence.logged = 0;
    $("#seq-log").replaceChildren();
    showSequence(progress);
  } catch (err) {
    error.textContent = err.message;
  }
});

$("#seq-stop").addEventListener("click", async () => {
  if (!sequence.name) return;
  try {
    await api("DELETE", `/api/sequences/${encodeURIComponent(sequence.name)}`);
  } catch (err) {
    $("#seq-error").textContent = err.message;
  }
});

function showSequence(progress) {
  if (progress.name !== sequence.name) return;
  const phase = $("#seq-phase");
  phase.textContent = progress.phase + (progress.error ? `: ${progress.error}` : "");
  phase.dataset.phase = progress.phase;
  $("#seq-stop").disabled = progress.phase !== "running";
  $("#seq-run").disabled = progress.phase === "running";
  if (progress.phase === "stopped" || !progress.laws) return;
  sequence.steps = progress.steps;
  $("#seq-steps").replaceChildren(
    ...progress.laws.map((text, i) => {
      const step = progress.steps[i];
      const status = !step ? "waiting" : step.outcome ? `${step.outcome}, state ${step.state ?? "?"}` : "running";
      return el(
        "li",
        { "data-step": i + 1, class: step ? (step.outcome ? "ended" : "current") : "waiting" },
        el("code", {}, text),
        el("span", { class: "step-status" }, ` — ${status}`),
      );
    }),
  );
  // Each step that ended is a transition, logged once.
  const ended = progress.steps.filter((s) => s.outcome);
  for (const step of ended.slice(sequence.logged)) {
    const k = progress.steps.indexOf(step) + 1;
    const next = k < progress.laws.length && progress.phase === "running" ? `step ${k + 1}` : "the end";
    const at = step.time === null ? "" : ` at t ${step.time.toFixed(2)} s`;
    $("#seq-log").append(
      el("li", {}, `step ${k} ${step.outcome} (state ${step.state ?? "?"})${at} → ${next}`),
    );
  }
  sequence.logged = ended.length;
}

// ---- The robot in its world ------------------------------------------------------------------

const view = {
  // uri -> the latest { time, scene }.
  robots: new Map(),
  // uri -> the views' bounds, fixed when its first scene arrives.
  bounds: new Map(),
};

function showScene(uri, time, scene) {
  view.robots.set(uri, { time, scene });
  const choice = $("#robot-choice");
  if (![...choice.options].some((o) => o.value === uri)) {
    choice.append(el("option", { value: uri }, uri.split("/")[3]));
  }
  $("#no-robot").hidden = true;
  if (choice.value !== uri) return;
  offerBodies(scene);
  if (!view.bounds.has(uri)) view.bounds.set(uri, boundsOf(scene));
  $("#robot-time").textContent = `t ${time.toFixed(2)} s`;
  const b = view.bounds.get(uri);
  drawView($("#view-top"), scene, 0, 1, b);
  drawView($("#view-side"), scene, 0, 2, b);
  drawCameras(scene.cameras);
}

function boundsOf(scene) {
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  const grow = (p) => {
    for (let a = 0; a < 3; a++) {
      lo[a] = Math.min(lo[a], p[a]);
      hi[a] = Math.max(hi[a], p[a]);
    }
  };
  for (const link of scene.links) link.points.forEach(grow);
  for (const body of scene.bodies) {
    // A floor or a wall far away would shrink everything else: keep to two metres around.
    grow(body.min.map((v) => Math.max(v, -2)));
    grow(body.max.map((v) => Math.min(v, 2)));
  }
  return { lo: lo.map((v) => v - 0.15), hi: hi.map((v) => v + 0.15) };
}

const HUES = { red: "#d62728", blue: "#1f77b4", green: "#2ca02c", yellow: "#e3b505" };

function rgb(c) {
  return `rgb(${c.map((v) => Math.round(v * 255)).join(",")})`;
}

function drawView(canvas, scene, ax, ay, bounds) {
  const g = canvas.getContext("2d");
  const w = canvas.width;
  const h = canvas.height;
  g.clearRect(0, 0, w, h);
  const span = Math.max(bounds.hi[ax] - bounds.lo[ax], bounds.hi[ay] - bounds.lo[ay]);
  const scale = Math.min(w, h) / span;
  const x = (p) => (p[ax] - bounds.lo[ax]) * scale + (w - (bounds.hi[ax] - bounds.lo[ax]) * scale) / 2;
  const y = (p) => h - ((p[ay] - bounds.lo[ay]) * scale + (h - (bounds.hi[ay] - bounds.lo[ay]) * scale) / 2);
  g.strokeStyle = "#eaecf0";
  g.strokeRect(0.5, 0.5, w - 1, h - 1);
  for (const body of scene.bodies) {
    g.fillStyle = rgb(body.colour);
    g.globalAlpha = body.kind === "object" ? 0.9 : 0.35;
    if (body.radius) {
      g.beginPath();
      g.arc(x(body.centre), y(body.centre), Math.max(2, body.radius * scale), 0, 2 * Math.PI);
      g.fill();
    } else {
      const x0 = x(body.min);
      const x1 = x(body.max);
      const y0 = y(body.min);
      const y1 = y(body.max);
      g.fillRect(Math.min(x0, x1), Math.min(y0, y1), Math.abs(x1 - x0), Math.abs(y1 - y0));
    }
  }
  // The robot's solid parts, each a capsule drawn to its width; red while it presses on an
  // obstacle.
  g.lineCap = "round";
  for (const solid of scene.solids || []) {
    g.globalAlpha = 0.35;
    g.strokeStyle = solid.pressing ? "#d92d20" : "#667085";
    g.lineWidth = Math.max(3, 2 * solid.radius * scale);
    g.beginPath();
    g.moveTo(x(solid.a), y(solid.a));
    g.lineTo(x(solid.b), y(solid.b));
    g.stroke();
  }
  g.lineCap = "butt";
  g.globalAlpha = 1;
  g.lineWidth = 3;
  g.lineJoin = "round";
  g.strokeStyle = "#344054";
  for (const link of scene.links) {
    g.beginPath();
    link.points.forEach((p, i) => (i === 0 ? g.moveTo(x(p), y(p)) : g.lineTo(x(p), y(p))));
    g.stroke();
  }
  g.fillStyle = "#1f5fbf";
  for (const camera of scene.cameras) {
    g.fillRect(x(camera.position) - 3, y(camera.position) - 3, 6, 6);
  }
}

function drawCameras(cameras) {
  // One image plane per camera, each hue a dot where the camera sees it.
  const byCamera = new Map();
  for (const c of cameras) {
    const [camera, hue] = c.name.split(".");
    if (!byCamera.has(camera)) byCamera.set(camera, []);
    byCamera.get(camera).push({ hue, heading: c.heading });
  }
  const box = $("#cameras");
  for (const [camera, seen] of byCamera) {
    let canvas = box.querySelector(`canvas[data-camera="${camera}"]`);
    if (!canvas) {
      canvas = el("canvas", { width: 150, height: 110, "data-camera": camera });
      box.append(el("figure", {}, canvas, el("figcaption", {}, camera)));
    }
    const g = canvas.getContext("2d");
    g.fillStyle = "#101828";
    g.fillRect(0, 0, canvas.width, canvas.height);
    g.strokeStyle = "#475467";
    g.beginPath();
    g.moveTo(canvas.width / 2, 0);
    g.lineTo(canvas.width / 2, canvas.height);
    g.moveTo(0, canvas.height / 2);
    g.lineTo(canvas.width, canvas.height / 2);
    g.stroke();
    const labels = [];
    for (const { hue, heading } of seen) {
      if (!heading) continue;
      labels.push(hue);
      // Headings on the image plane, the centre at 0; the box spans -1..1 across.
      const u = Math.max(-1, Math.min(1, heading[0]));
      const v = Math.max(-1, Math.min(1, heading[1]));
      g.fillStyle = HUES[hue] || "#fff";
      g.beginPath();
      g.arc((u + 1) * canvas.width / 2, (1 - v) * canvas.height / 2, 5, 0, 2 * Math.PI);
      g.fill();
    }
    canvas.dataset.sees = labels.join(",");
  }
}

// A robot no longer served says so in the view (its last picture stays).
function markGoneRobots() {
  const served = new Set(state.directory.robots);
  for (const option of $("#robot-choice").options) {
    const gone = !served.has(option.value);
    option.textContent = option.value.split("/")[3] + (gone ? " (gone)" : "");
    if (gone && option.value === $("#robot-choice").value) {
      $("#robot-time").textContent = "gone: not served any more";
    }
  }
}

// ---- Moving a body of the robot's world ------------------------------------------------------

// The bodies of the chosen robot's scene, offered to move; choosing one fills in where it is.
function offerBodies(scene) {
  const select = $("#move-body");
  const names = scene.bodies.map((b) => b.name);
  if (names.join("\n") === [...select.options].map((o) => o.value).join("\n")) return;
  const chosen = select.value;
  select.replaceChildren(...names.map((n) => el("option", { value: n }, n)));
  if (names.includes(chosen)) select.value = chosen;
  fillBodyPosition();
}

function fillBodyPosition() {
  const latest = view.robots.get($("#robot-choice").value);
  const body = latest && latest.scene.bodies.find((b) => b.name === $("#move-body").value);
  if (!body) return;
  ["x", "y", "z"].forEach((axis, i) => {
    $(`#move-${axis}`).value = body.centre[i].toFixed(3);
  });
}

$("#move-body").addEventListener("change", fillBodyPosition);

$("#move-go").addEventListener("click", async () => {
  const error = $("#move-error");
  const done = $("#move-done");
  error.textContent = "";
  done.textContent = "";
  const uri = $("#robot-choice").value;
  const name = $("#move-body").value;
  const fields = ["x", "y", "z"].map((axis) => $(`#move-${axis}`).value.trim());
  const position = fields.map(Number);
  if (!uri || !name) {
    error.textContent = "no robot or body to move";
    return;
  }
  if (fields.some((f) => f === "") || position.some((p) => !Number.isFinite(p))) {
    error.textContent = "a position is three numbers: x, y and z in metres, in the world frame";
    return;
  }
  const [, node, , robot] = uri.split("/");
  try {
    await api("PUT", `/api/robots/${node}/${robot}/bodies/${encodeURIComponent(name)}`, { position });
    done.textContent = `${name} moved to (${position.map((p) => p.toFixed(3)).join(", ")})`;
  } catch (e) {
    error.textContent = e.message;
  }
});

$("#robot-choice").addEventListener("change", () => {
  const uri = $("#robot-choice").value;
  const latest = view.robots.get(uri);
  if (latest) showScene(uri, latest.time, latest.scene);
  // Another robot's bodies may share the names: where they are is its own.
  fillBodyPosition();
});

renderDraft();
connect();
