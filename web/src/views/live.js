// The live page of an execution: boat, heading and trail; the branch being followed; each
// uncertain passage coloured by what the boat knows; the timer; the link, which reconnects by
// itself after a Wi-Fi drop and catches up from the server's history.

import { api } from "../api.js";
import { h, metres, show } from "../dom.js";
import { L, lakeMap } from "../map.js";
import { canOperate, crumbs } from "../state.js";
import { drawGraph, drawNodes, loadPolicy, pairKey, showGraphImagery } from "./policy.js";

const panel = () => document.getElementById("panel");

function boatIcon(headingRad) {
  const degrees = (headingRad * 180) / Math.PI;
  return L.divIcon({
    className: "",
    html: `<svg class="boat-icon" width="28" height="28" viewBox="-14 -14 28 28" style="transform: rotate(${degrees}deg)"><path d="M0,-12 L8,10 L0,5 L-8,10 Z" fill="#d35400" stroke="#fff" stroke-width="2"/></svg>`,
    iconSize: [28, 28],
    iconAnchor: [14, 14],
  });
}

export async function liveView(executionId) {
  const execution = await api.get(`/v1/executions/${executionId}`);
  const { policy, instance, graph, branches } = await loadPolicy(execution.policy_id);
  crumbs(["Areas", "#/"], [`Policy ${policy.id}`, `#/policies/${policy.id}`], [`Execution ${executionId}`, location.hash]);
  if (graph) {
    await showGraphImagery(graph);
    lakeMap.fitBbox(graph.bounds);
  }

  const link = document.getElementById("link");
  const fields = {
    mode: h("dd", { id: "mode" }, "–"),
    position: h("dd", { id: "position" }, "–"),
    speed: h("dd", { id: "speed" }, "–"),
    node: h("dd", { id: "node" }, "–"),
    seq: h("dd", { id: "seq" }, "–"),
    visited: h("dd", { id: "visited" }, "–"),
  };
  const timer = h("div", { class: "timer", id: "timer" }, "no timer running");
  const health = h("ul", { class: "list", id: "health" });
  const edges = h("ul", { class: "list", id: "edges" });
  const commandBox = h("div", { id: "commands" });

  let last = null;
  let lastSeq = -1;
  let socket = null;
  let retry = 0;
  let stopped = false;
  let timerDeadline = null;
  const trail = [];

  function render() {
    if (!last) return;
    lakeMap.clear("graph", "nodes", "boat", "branches");
    const states = {};
    for (const [key, value] of Object.entries(last.edge_states || {})) {
      const [u, v] = key.split("-");
      states[pairKey(u, v)] = value;
    }
    if (graph) drawGraph(graph.geojson, lakeMap.group("graph"), { states });
    drawNodes(instance, lakeMap.group("nodes"), new Set(last.visited_targets || []));
    if (branches) {
      const normal = (edge, state) => `${pairKey(...edge)}:${state}`;
      const taken = (last.decision_path || []).map((t) => {
        const [edge, state] = t.split(":");
        return normal(edge.split("-"), state);
      });
      const matches = branches.features.filter((f) => {
        const keys = f.properties.outcomes.map((o) => normal(o.edge, o.state));
        return taken.every((t, i) => keys[i] === t);
      });
      for (const f of matches) {
        // A wide, faint halo: the passages' colours stay readable through it.
        L.geoJSON(f, { style: { color: "#6b2fb3", weight: 10, opacity: 0.2 }, interactive: false }).addTo(lakeMap.group("branches"));
      }
    }
    const boat = lakeMap.group("boat");
    L.polyline(trail, { color: "#d35400", weight: 2, opacity: 0.8 }).addTo(boat);
    L.marker([last.lat, last.lon], { icon: boatIcon(last.heading_rad), title: "boat" }).addTo(boat);

    fields.mode.textContent = last.mode;
    fields.position.textContent = `${last.lat.toFixed(6)}, ${last.lon.toFixed(6)}`;
    fields.speed.textContent = `${last.speed_mps.toFixed(2)} m/s`;
    fields.node.textContent = last.node ?? "–";
    fields.seq.textContent = String(last.seq);
    fields.visited.textContent = `${(last.visited_targets || []).length} of ${instance.targets.length}`;
    show(health, Object.entries(last.health || {}).map(([node, value]) => h("li", {}, `${node}: `, h("b", {}, value))));
    // A passage the watchdog ended with no fix to time it by is taken as blocked: say so, so
    // the operator can check it.
    const undecided = new Set(last.undecided_edges || []);
    show(edges, Object.entries(last.edge_states || {}).map(([edge, state]) => h("li", {}, h("span", { class: `tag ${state}` }, state), ` ${edge}`,
      undecided.has(edge) ? h("span", { class: "tag undecided", title: "no good GPS fix to time the attempt: taken as blocked" }, "undecided") : null)));
    timerDeadline = last.timer_edge && last.timer_remaining_s !== null && last.timer_remaining_s !== undefined
      ? { edge: last.timer_edge, at: performance.now() + 1000 * last.timer_remaining_s }
      : null;
    tick();
  }

  function tick() {
    if (!timerDeadline) {
      timer.textContent = "no timer running";
      return;
    }
    const left = Math.max(0, (timerDeadline.at - performance.now()) / 1000);
    timer.textContent = `${timerDeadline.edge}: ${Math.floor(left / 60)}:${String(Math.floor(left % 60)).padStart(2, "0")} left`;
  }
  const ticker = setInterval(tick, 250);

  function receive(state) {
    if (state.seq <= lastSeq) return; // a replay of what we have
    lastSeq = state.seq;
    last = state;
    trail.push([state.lat, state.lon]);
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
      if (event.code === 4401 || event.code === 4403 || event.code === 4404) {
        setLink(false, `refused: ${event.reason}`);
        return;
      }
      retry += 1;
      const wait = Math.min(10_000, 500 * 2 ** Math.min(retry, 5));
      setLink(false, `link lost, retrying in ${(wait / 1000).toFixed(1)} s`);
      setTimeout(connect, wait);
    };
  }

  async function command(name) {
    try {
      const body = { command: name };
      if (name === "mark_blocked" && last && last.timer_edge) body.edge = last.timer_edge;
      const sent = await api.post(`/v1/executions/${executionId}/commands`, body);
      show(commandBox, h("div", { class: "muted" }, `sent ${sent.command} (#${sent.id})`));
    } catch (error) {
      show(commandBox, h("div", { class: "error" }, error.message));
    }
  }

  show(panel(),
    h("h2", {}, `Execution ${executionId} · ${execution.boat}`),
    h("dl", { class: "stats" },
      h("dt", {}, "Mode"), fields.mode, h("dt", {}, "Position"), fields.position,
      h("dt", {}, "Speed"), fields.speed, h("dt", {}, "Last node"), fields.node,
      h("dt", {}, "Targets visited"), fields.visited, h("dt", {}, "State #"), fields.seq,
      h("dt", {}, "Expected travel"), h("dd", {}, metres(policy.expected_cost))),
    h("h3", {}, "Timer"), timer,
    h("h3", {}, "Uncertain passages"), edges,
    h("h3", {}, "Health"), health,
    canOperate() ? [h("h3", {}, "Operator"),
      h("div", { class: "row", id: "operator" },
        h("button", { onclick: () => command("pause") }, "Pause"),
        h("button", { onclick: () => command("resume") }, "Resume"),
        h("button", { onclick: () => command("return_home") }, "Return home"),
        h("button", { class: "danger", onclick: () => command("mark_blocked") }, "Mark edge blocked")),
      commandBox] : null);
  setLink(false, "connecting");
  connect();
  return () => {
    stopped = true;
    clearInterval(ticker);
    if (socket) socket.close();
    link.textContent = "";
    link.className = "link";
  };
}
