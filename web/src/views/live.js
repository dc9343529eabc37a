// The live page of an execution: boat, heading and trail; the branch it is following; each
// uncertain passage coloured by what the boat knows, the one being tried marked; the timer on
// the boat's clock; a summary when the mission is over. The link reconnects by itself after a
// Wi-Fi drop and catches up from the server's history.

import { api } from "../api.js";
import { h, metres, show } from "../dom.js";
import {
  COLOURS, drawGraph, drawHalo, drawNodes, fitLake, instanceGeojson, loadPolicy, pairKey,
  showGraphImagery, swatch,
} from "../lake.js";
import { L, lakeMap } from "../map.js";
import { canOperate, crumbs } from "../state.js";

const panel = () => document.getElementById("panel");

const MODES = {
  travel: "sailing to the next node",
  attempt: "trying an uncertain passage",
  hold: "sampling",
  return: "turning back from a blocked passage",
  homing: "returning home",
  paused: "paused by the operator",
  done: "mission over",
};

const LIVE_LEGEND = [
  [swatch.boat(), "the boat and its heading"],
  [swatch.line(COLOURS.boat, { dashed: true, width: 3 }), "its track, dotted"],
  [swatch.line(COLOURS.route, { width: 9, halo: true }), "the branch it expects to sail"],
  [swatch.ramp(), "uncertain passage, not yet tried: yellow rarely blocked, orange often"],
  [swatch.line(COLOURS.open), "passage found open"],
  [swatch.line(COLOURS.blocked), "passage found blocked"],
  [swatch.line("#fff", { width: 8, backdrop: true }), "white edging: the passage being tried"],
  [swatch.line(COLOURS.windy, { dashed: true }), "dashed: windy open-water crossing"],
  [swatch.marker("target", "1"), "target to sample"],
  [swatch.marker("visited", "1"), "target sampled"],
  [swatch.marker("start", "0"), "start; node ids as the policy names them"],
];

const SVG = "http://www.w3.org/2000/svg";
const CONFIRM_S = 10; // a command no state from the boat acknowledges by then: said in red
const QUIET_S = 5; // no state from the boat for this long: amber
const SILENT_S = 30; // ...and this long: red

function svg(tag, attributes, ...children) {
  const element = document.createElementNS(SVG, tag);
  for (const [key, value] of Object.entries(attributes)) element.setAttribute(key, value);
  element.append(...children);
  return element;
}

function boatIcon(headingRad) {
  const degrees = (headingRad * 180) / Math.PI;
  // Half-filled: a node marker under the boat (the start, at first) stays readable.
  const arrow = svg("path", {
    d: "M0,-13 L9,11 L0,6 L-9,11 Z", fill: COLOURS.boat, "fill-opacity": "0.55",
    stroke: COLOURS.boat, "stroke-width": "2.5", "stroke-linejoin": "round",
  });
  return L.divIcon({
    className: "",
    html: svg("svg", {
      class: "boat-icon", width: "30", height: "30", viewBox: "-15 -15 30 30",
      style: `transform: rotate(${degrees}deg)`,
    }, arrow),
    iconSize: [30, 30],
    iconAnchor: [15, 15],
  });
}

function haversine([lat1, lon1], [lat2, lon2]) {
  const r = 6_371_000;
  const rad = Math.PI / 180;
  const a = Math.sin(((lat2 - lat1) * rad) / 2) ** 2
    + Math.cos(lat1 * rad) * Math.cos(lat2 * rad) * Math.sin(((lon2 - lon1) * rad) / 2) ** 2;
  return 2 * r * Math.asin(Math.sqrt(a));
}

function clock(seconds) {
  const s = Math.max(0, Math.round(seconds));
  const hours = Math.floor(s / 3600);
  const mm = String(Math.floor((s % 3600) / 60)).padStart(hours ? 2 : 1, "0");
  return `${hours ? `${hours}:` : ""}${mm}:${String(s % 60).padStart(2, "0")}`;
}

export async function liveView(executionId) {
  const execution = await api.get(`/v1/executions/${executionId}`);
  const { policy, instance, graph, branches } = await loadPolicy(execution.policy_id);
  crumbs(["Areas", "#/"], [`Policy ${policy.id}`, `#/policies/${policy.id}`], [`Execution ${executionId}`, location.hash]);
  fitLake(graph, instance);
  if (graph) await showGraphImagery(graph);
  const geojson = graph ? graph.geojson : instanceGeojson(instance);
  lakeMap.setLegend(LIVE_LEGEND);

  const link = document.getElementById("link");
  const fields = {
    mode: h("dd", { id: "mode" }, "–"),
    heard: h("dd", { id: "heard" }, "–"),
    position: h("dd", { id: "position" }, "–"),
    speed: h("dd", { id: "speed" }, "–"),
    node: h("dd", { id: "node" }, "–"),
    visited: h("dd", { id: "visited" }, "–"),
    sailed: h("dd", { id: "sailed" }, "–"),
    elapsed: h("dd", { id: "elapsed" }, "–"),
    seq: h("dd", { id: "seq" }, "–"),
  };
  const speedRow = [h("dt", {}, "Speed"), fields.speed];
  const scaleNote = h("div", { class: "warn", id: "time-scale", hidden: true });
  const timer = h("div", { class: "timer", id: "timer" }, "no timer running");
  const timerNote = h("div", { class: "muted", id: "timer-note" });
  const summary = h("div", { id: "summary" });
  const health = h("ul", { class: "list", id: "health" });
  const edges = h("ul", { class: "list", id: "edges" });
  const commandBox = h("div", { id: "commands" });
  const buttons = [
    h("button", { onclick: () => command("pause") }, "Pause"),
    h("button", { onclick: () => command("resume") }, "Resume"),
    h("button", { onclick: () => command("return_home") }, "Return home"),
    h("button", { class: "danger", onclick: () => command("mark_blocked") }, "Mark edge blocked"),
    h("button", { class: "danger", id: "estop", title: "disarm the motors now (on an autopilot); Resume re-arms", onclick: () => command("estop") }, "Emergency stop"),
  ];

  let first = null;
  let last = null;
  let lastSeq = -1;
  let socket = null;
  let retry = 0;
  let stopped = false;
  let timerDeadline = null;
  let sailed = 0;
  const trail = [];
  // A policy the boat solved on board (it met a blocked waterway, or an operator added a
  // target): fetched once its state names it; from then on the branch drawn is the new one.
  let replanned = null;
  let fetchingReplan = null;
  const replanBox = h("div", { id: "replan" });
  // The node an operator's Add target names: typed, or picked by clicking a node on the map.
  const targetNode = h("input", { name: "node", id: "add-target-node", placeholder: "node id, or click a node", size: 14 });

  function followReplan() {
    const sha = last.policy_sha256;
    if (!sha || sha === execution.policy_sha256 || (replanned && replanned.policy_sha256 === sha) || fetchingReplan === sha) return;
    fetchingReplan = sha;
    api.get(`/v1/executions/${executionId}/replans`).then((all) => {
      const found = all.find((r) => r.policy_sha256 === sha);
      fetchingReplan = null;
      if (found) { replanned = found; render(); }
    }).catch(() => { fetchingReplan = null; });
  }

  function replanText(report) {
    if (!report) return null;
    const cost = report.expected_cost_m === null || report.expected_cost_m === undefined ? "no policy: going home" : `expected ${metres(report.expected_cost_m)} more from there (${report.status})`;
    const dropped = report.dropped_targets && report.dropped_targets.length ? `; ${report.dropped_targets.join(", ")} now out of reach` : "";
    const drawn = replanned && replanned.policy_sha256 === report.policy_sha256 ? " The branch drawn is the new plan's." : "";
    return h("div", { class: "warn" }, h("b", {}, `Replanned on board${report.number > 1 ? ` (${report.number}×)` : ""}: `),
      `at node ${report.node}, ${report.reason}; ${cost}${dropped}.${drawn}`);
  }

  // The branch the boat expects to sail: of those that agree with what it has learnt, the most
  // probable (drawing all of them stacks into a purple that hides the passages).
  function expectedBranch() {
    const mapped = replanned && replanned.policy_sha256 === last.policy_sha256 ? replanned.branches : branches;
    if (!mapped) return null;
    const normal = (edge, state) => `${pairKey(...edge)}:${state}`;
    const taken = (last.decision_path || []).map((t) => {
      const [edge, state] = t.split(":");
      return normal(edge.split("-"), state);
    });
    const matches = mapped.features.filter((f) => {
      const keys = f.properties.outcomes.map((o) => normal(o.edge, o.state));
      return taken.every((t, i) => keys[i] === t);
    });
    return matches.reduce((best, f) => (!best || f.properties.probability > best.properties.probability ? f : best), null);
  }

  function render() {
    if (!last) { // no word from the boat yet: its lake and nodes, so the page is never blank
      lakeMap.clear("passages", "waterways", "nodes", "boat", "halo");
      drawGraph(geojson, { waterways: false });
      drawNodes(instance, {});
      fields.mode.textContent = "no word from the boat yet";
      return;
    }
    followReplan();
    show(replanBox, replanText(last.replan));
    lakeMap.clear("passages", "waterways", "nodes", "boat", "halo");
    const states = {};
    for (const [key, value] of Object.entries(last.edge_states || {})) {
      const [u, v] = key.split("-");
      states[pairKey(u, v)] = value;
    }
    const trying = last.timer_edge ? pairKey(...last.timer_edge.split("-")) : null;
    drawGraph(geojson, { states, trying, waterways: false });
    const added = last.added_targets || [];
    drawNodes(added.length ? { ...instance, targets: [...instance.targets, ...added] } : instance, {
      visited: new Set((last.visited_targets || []).map(String)),
      onClick: canOperate() ? (id) => { targetNode.value = id; targetNode.focus(); } : null, // a node picked for Add target
    });
    const branch = last.mode === "done" ? null : expectedBranch();
    if (branch) drawHalo([branch]);
    const boat = lakeMap.group("boat", { pane: "boat" });
    // Dotted, so the track never reads as a passage found blocked (solid red).
    L.polyline(trail, { pane: "boat", color: COLOURS.boat, weight: 3, opacity: 0.9, dashArray: "1 6", lineCap: "round", interactive: false }).addTo(boat);
    L.marker([last.lat, last.lon], { pane: "boat", icon: boatIcon(last.heading_rad), title: "boat", keyboard: false }).addTo(boat);
    panel().dataset.branch = branch ? `${replanned && replanned.policy_sha256 === last.policy_sha256 ? `r${replanned.number}:` : ""}${branch.properties.index}` : "";

    const done = last.mode === "done";
    fields.mode.textContent = MODES[last.mode] || last.mode;
    fields.position.textContent = `${last.lat.toFixed(6)}, ${last.lon.toFixed(6)}`;
    fields.speed.textContent = `${last.speed_mps.toFixed(2)} m/s`;
    for (const element of speedRow) element.hidden = done;
    fields.node.textContent = last.node ?? "–";
    fields.visited.textContent = `${(last.visited_targets || []).length} of ${allTargets().length}`;
    fields.sailed.textContent = metres(sailed);
    fields.seq.textContent = String(last.seq);
    const elapsed = (Date.parse(last.time_utc) - Date.parse(first.time_utc)) / 1000;
    fields.elapsed.textContent = clock(elapsed);
    const scale = last.time_scale || 1;
    scaleNote.hidden = scale === 1;
    scaleNote.textContent = `Simulated boat: its clock runs ${scale}× faster than real time. Times here are the boat's.`;
    show(health, Object.entries(last.health || {}).map(([node, value]) => h("li", {}, `${node}: `, h("b", {}, value))));
    // A passage the watchdog ended with no fix to time it by is taken as blocked: say so, so
    // the operator can check it.
    const undecided = new Set(last.undecided_edges || []);
    const uncertain = new Set(instance.edges.filter((e) => e.p_block > 0).map((e) => pairKey(e.u, e.v)));
    show(edges, Object.entries(last.edge_states || {}).map(([edge, state]) => h("li", { class: edge === last.timer_edge ? "trying" : "" },
      h("span", { class: `tag ${state}` }, state === "ambiguous" ? (edge === last.timer_edge ? "trying now" : "not yet known") : state === "traversable" ? "open" : state),
      ` ${edge}`,
      uncertain.has(pairKey(...edge.split("-"))) ? null : h("span", { class: "muted" }, " · a waterway the plan took as open"),
      undecided.has(edge) ? h("span", { class: "tag undecided", title: "no good GPS fix to time the attempt: taken as blocked" }, "undecided") : null)));
    for (const button of buttons) button.disabled = done;
    show(summary, done ? summaryBox(elapsed) : null);
    timerDeadline = last.timer_edge && last.timer_remaining_s !== null && last.timer_remaining_s !== undefined
      ? { edge: last.timer_edge, left: last.timer_remaining_s, at: performance.now(), scale }
      : null;
    tick();
  }

  // The policy visits every target this world lets it reach: those left lie beyond blockages.
  function sampledText() {
    const sampled = (last.visited_targets || []).map(String);
    const targets = allTargets();
    const left = targets.filter((t) => !sampled.includes(t));
    const list = sampled.length ? `: ${sampled.join(", ")}` : "";
    const why = left.length ? `; ${left.join(", ")} beyond blocked passages, out of reach` : "";
    return `${sampled.length} of ${targets.length}${list}${why}`;
  }

  // The mission's targets and those an operator added underway.
  function allTargets() {
    return [...instance.targets.map(String), ...(last.added_targets || []).map(String)];
  }

  function summaryBox(elapsed) {
    const found = Object.entries(last.edge_states || {}).filter(([, s]) => s !== "ambiguous");
    return h("div", { class: "summary" },
      h("h3", {}, "Mission over"),
      h("dl", { class: "stats" },
        h("dt", {}, "Sailed"), h("dd", {}, `${metres(sailed)} (expected ${metres(policy.expected_cost)})`),
        h("dt", {}, "Time"), h("dd", {}, `${clock(elapsed)} on the boat's clock`),
        h("dt", {}, "Targets sampled"), h("dd", {}, sampledText()),
        h("dt", {}, "Passages found"), h("dd", {}, found.length ? found.map(([e, s]) => `${e} ${s === "traversable" ? "open" : s}`).join(", ") : "none tried")));
  }

  // How long since the boat last said anything (since this page connected, for a boat that
  // said nothing new since): apart from the page's own link to the server.
  let heardAt = null;
  function showHeard() {
    if (heardAt === null || (last && last.mode === "done")) {
      fields.heard.textContent = heardAt === null ? "nothing yet" : "the mission is over";
      fields.heard.className = "";
      return;
    }
    const quiet = (performance.now() - heardAt) / 1000;
    const level = quiet >= SILENT_S ? "silent" : quiet >= QUIET_S ? "quiet" : "fresh";
    fields.heard.className = `heard ${level}`;
    fields.heard.dataset.level = level;
    fields.heard.textContent = level === "fresh" ? "just now" : `no word from the boat for ${Math.floor(quiet)} s`;
  }

  function tick() {
    showCommands();
    showHeard();
    if (!timerDeadline) {
      timer.textContent = "no timer running";
      timerNote.textContent = "";
      return;
    }
    const boatSeconds = ((performance.now() - timerDeadline.at) / 1000) * timerDeadline.scale;
    timer.textContent = `${timerDeadline.edge}: ${clock(timerDeadline.left - boatSeconds)} left`;
    timerNote.textContent = timerDeadline.scale === 1
      ? "If the boat has not crossed when it runs out, the passage counts as blocked."
      : `On the boat's clock, ${timerDeadline.scale}× real time. If the boat has not crossed when it runs out, the passage counts as blocked.`;
  }
  const ticker = setInterval(tick, 250);

  function receive(state) {
    if (state.seq <= lastSeq) return; // a replay of what we have
    heardAt = performance.now(); // a new state: a replay after a reconnect says nothing new
    lastSeq = state.seq;
    if (!first) first = state;
    last = state;
    const here = [state.lat, state.lon];
    if (trail.length) sailed += haversine(trail.at(-1), here);
    trail.push(here);
    if (trail.length > 5000) trail.shift();
    panel().dataset.trailPoints = String(trail.length);
  }

  function setLink(up, text) {
    link.className = `link ${up ? "up" : "down"}`;
    link.textContent = text;
    link.dataset.state = up ? "up" : "down";
  }

  function connect() {
    if (stopped) return;
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    // The token goes in the first message, never in the URL (which access logs keep).
    socket = new WebSocket(`${scheme}://${location.host}/v1/executions/${executionId}/live?after_seq=${lastSeq}`);
    let pending = false;
    socket.onopen = () => {
      socket.send(JSON.stringify({ token: api.token || null }));
      retry = 0;
      setLink(true, "live");
    };
    socket.onmessage = (event) => {
      receive(JSON.parse(event.data));
      if (!pending) {
        pending = true;
        requestAnimationFrame(() => { pending = false; render(); });
      }
    };
    socket.onclose = (event) => {
      if (stopped) return;
      if ([4401, 4403, 4404, 4422].includes(event.code)) {
        setLink(false, `refused: ${event.reason}`);
        return;
      }
      retry += 1;
      const wait = Math.min(10_000, 500 * 2 ** Math.min(retry, 5));
      setLink(false, `link lost, retrying in ${(wait / 1000).toFixed(1)} s`);
      setTimeout(connect, wait);
    };
  }

  // Each command's lifecycle: sent, then applied once a state from the boat acknowledges its
  // id (`last_command_id`), or "not confirmed" in red past CONFIRM_S.
  const sentCommands = new Map();
  let commandError = null;

  function showCommands() {
    const now = performance.now();
    const lines = [...sentCommands].reverse().slice(0, 5).map(([id, c]) => {
      if (c.appliedAt === undefined && last && last.last_command_id >= id) c.appliedAt = now;
      const late = c.appliedAt === undefined && (now - c.at) / 1000 > CONFIRM_S;
      const status = c.appliedAt !== undefined ? "applied" : late ? "unconfirmed" : "sent";
      const took = c.appliedAt !== undefined ? (c.appliedAt - c.at) / 1000 : 0;
      const words = {
        applied: `applied on board after ${took < 1 ? "under a second" : `${Math.round(took)} s`}`,
        unconfirmed: `not confirmed by the boat after ${CONFIRM_S} s`,
        sent: "sent, waiting for the boat",
      }[status];
      return h("div", { class: `command ${status === "unconfirmed" ? "error" : status === "sent" ? "muted" : "applied"}`, dataset: { command: id, status } },
        `${c.name} (#${id}): ${words}`);
    });
    show(commandBox, commandError ? h("div", { class: "error" }, commandError) : null, lines);
  }

  async function command(name, extra = {}) {
    try {
      const body = { command: name, ...extra };
      if (name === "mark_blocked" && last && last.timer_edge) body.edge = last.timer_edge;
      const sent = await api.post(`/v1/executions/${executionId}/commands`, body);
      commandError = null;
      sentCommands.set(sent.id, { name: sent.command, at: performance.now() });
    } catch (error) {
      commandError = error.message;
    }
    showCommands();
  }

  show(panel(),
    h("h2", {}, `Execution ${executionId} · ${execution.boat}`),
    scaleNote,
    h("dl", { class: "stats" },
      h("dt", {}, "Doing"), fields.mode, h("dt", {}, "Last word"), fields.heard,
      h("dt", {}, "Position"), fields.position,
      ...speedRow, h("dt", {}, "Last node"), fields.node,
      h("dt", {}, "Targets sampled"), fields.visited,
      h("dt", {}, "Sailed"), fields.sailed, h("dt", {}, "Mission time"), fields.elapsed,
      h("dt", {}, "Expected travel"), h("dd", {}, metres(policy.expected_cost)),
      h("dt", {}, "State #"), fields.seq),
    summary, replanBox,
    h("h3", {}, "Timer"), timer, timerNote,
    h("h3", {}, "Uncertain passages"), edges,
    h("h3", {}, "Health"), health,
    canOperate() ? [h("h3", {}, "Operator"), h("div", { class: "row", id: "operator" }, buttons), addTargetForm(), commandBox] : null);
  // A node of the graph (as the policy names them) the boat should sample too: it replans at
  // the next node it reaches.
  function addTargetForm() {
    const button = h("button", { type: "submit" }, "Add target");
    buttons.push(button);
    return h("form", { class: "row", id: "add-target", onsubmit: (event) => {
      event.preventDefault();
      if (targetNode.value.trim()) command("add_target", { node: targetNode.value.trim() });
    } }, targetNode, button);
  }

  setLink(false, "connecting");
  render();
  connect();
  return () => {
    stopped = true;
    clearInterval(ticker);
    if (socket) socket.close();
    link.textContent = "";
    link.className = "link";
  };
}
