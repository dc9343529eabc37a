// Drawing a lake graph, its nodes and a policy's routes, one colour language for every page
// (and the server's figures): uncertain passages from yellow (rarely blocked) to deep orange,
// green once found open, red once found blocked; dashed when the crossing is windy open water;
// the route in purple; targets purple until sampled, then green; the start black.

import { api } from "./api.js";
import { h, metres, percent } from "./dom.js";
import { L, lakeMap, polylineDecorator } from "./map.js";

export const COLOURS = {
  waterway: "#f3f6f9",
  open: "#1a9c4a",
  blocked: "#d33a2c",
  route: "#6b2fb3",
  windy: "#e6a700",
  boat: "#d35400",
};

export function pairKey(a, b) {
  return [String(a), String(b)].sort().join("-");
}

export function outcomeKey(outcomes) {
  return outcomes.map((o) => `${pairKey(o.edge[0], o.edge[1])}:${o.state}`).join("|");
}

// Blocking probability to colour: yellow when rarely blocked through deep orange at 0.6 and
// above. Red is kept for a passage found blocked, green for one found open.
export function edgeColour(pBlock) {
  const t = Math.min(1, pBlock / 0.6);
  return `hsl(${55 - 30 * t}, 95%, ${50 - 10 * t}%)`;
}

const STATE_COLOUR = { traversable: COLOURS.open, blocked: COLOURS.blocked };

// The lake graph. Uncertain passages always; the sure waterways (often a hundred edges) only
// when `waterways` is true, faint. `states` colours what the boat has learnt; `trying` is the
// passage being attempted now.
export function drawGraph(geojson, { states = {}, trying = null, waterways = true } = {}) {
  const passages = lakeMap.group("passages", { pane: "graph" });
  const sure = lakeMap.group("waterways", { pane: "graph", inControl: "all waterways (sure edges)", shown: waterways });
  for (const f of geojson.features) {
    const p = f.properties;
    if (f.geometry.type === "Point") continue;
    if (p.kind === "windy_area") {
      L.geoJSON(f, { pane: "graph", interactive: false, style: { color: COLOURS.windy, weight: 1.5, dashArray: "3 4", fillColor: COLOURS.windy, fillOpacity: 0.18 } }).addTo(passages);
      continue;
    }
    const key = pairKey(p.u, p.v);
    if (!(p.p_block > 0)) {
      if (states[key] === "blocked") { // a waterway the plan took as open, found blocked
        const line = L.geoJSON(f, { pane: "graph", style: { color: STATE_COLOUR.blocked, weight: 5, opacity: 1, className: "edge edge-sure-blocked" } });
        line.eachLayer((l) => { l.options.edgeKey = key; l.bindTooltip(h("span", {}, `${p.u}–${p.v} · a waterway taken as open, found blocked: the boat replanned`), { sticky: true }); });
        line.addTo(passages);
        continue;
      }
      L.geoJSON(f, { pane: "graph", interactive: false, style: { color: COLOURS.waterway, weight: 2, opacity: 0.75, className: "edge edge-sure" } }).addTo(sure);
      continue;
    }
    const state = states[key];
    const colour = STATE_COLOUR[state] || edgeColour(p.p_block);
    if (key === trying) {
      L.geoJSON(f, { pane: "graph", interactive: false, style: { color: "#fff", weight: 13, opacity: 0.9, className: "edge-trying" } }).addTo(passages);
    }
    const layer = L.geoJSON(f, {
      pane: "graph",
      style: { color: colour, weight: 5, opacity: 1, dashArray: p.kind === "windy" ? "9 6" : null, className: `edge edge-${p.kind}` },
    });
    layer.eachLayer((line) => {
      line.options.edgeKey = key; // for tests and tooltips: which passage this stroke is
      const what = p.kind === "windy" ? "windy open-water crossing" : "narrow passage";
      const known = state ? ` · found ${state === "traversable" ? "open" : state}` : "";
      const learnt = p.p_block_satellite !== undefined
        ? ` (satellite ${percent(p.p_block_satellite)}, moved by ${p.observations} observation${p.observations === 1 ? "" : "s"})`
        : "";
      line.bindTooltip(h("span", {}, `${p.u}–${p.v} · ${metres(p.cost_m)} · ${what}, blocked with p = ${percent(p.p_block)}${learnt}${known}`), { sticky: true });
    });
    layer.addTo(passages);
  }
}

// The start, the targets (green once sampled) and the nodes the policy names (the ends of
// uncertain passages), each labelled with its id, as the decision tree names them.
export function drawNodes(instance, { visited = new Set(), order = new Map(), onClick = null } = {}) {
  const group = lakeMap.group("nodes", { pane: "nodes" });
  const targets = new Set(instance.targets.map(String));
  const named = new Set();
  for (const e of instance.edges) if (e.p_block > 0) named.add(String(e.u)).add(String(e.v));
  for (const node of instance.nodes) {
    if (node.lon === undefined || node.lon === null) continue;
    const id = String(node.id);
    const kind = id === String(instance.start) ? "start" : targets.has(id) ? (visited.has(id) ? "visited" : "target") : named.has(id) ? "junction" : null;
    if (!kind) continue;
    const size = kind === "junction" ? 16 : 22;
    const title = { start: `start (node ${id})`, visited: `target ${id}, sampled`, target: `target ${id}`, junction: `node ${id}` }[kind];
    const marker = L.marker([node.lat, node.lon], {
      pane: "nodes",
      // An element, not an HTML string: node ids come from whoever wrote the instance.
      icon: L.divIcon({ className: "", html: h("div", { class: `marker ${kind}`, dataset: { node: id } }, id), iconSize: [size, size], iconAnchor: [size / 2, size / 2] }),
      title,
      keyboard: false,
    }).addTo(group);
    if (onClick) marker.on("click", () => onClick(id));
    if (order.has(id)) {
      L.marker([node.lat, node.lon], {
        pane: "nodes",
        interactive: false,
        icon: L.divIcon({ className: "", html: h("div", { class: "order", dataset: { node: id } }, `#${order.get(id)}`), iconSize: [26, 16], iconAnchor: [-10, 20] }),
      }).addTo(group);
    }
  }
}

// A branch's route in purple with arrows along it, and a cross where a blocked attempt turned
// back. Its visiting order goes on the nodes (`drawNodes`' `order`).
export async function drawRoute(feature) {
  const group = lakeMap.group("route", { pane: "route" });
  const line = L.geoJSON(feature, { pane: "route", interactive: false, style: { color: COLOURS.route, weight: 4, opacity: 0.95, className: "route" } }).addTo(group);
  for (const turn of feature.properties.turn_backs || []) {
    L.marker([turn.at[1], turn.at[0]], {
      pane: "route",
      icon: L.divIcon({ className: "", html: h("div", { class: "turn-back" }, "✕"), iconSize: [16, 16], iconAnchor: [8, 8] }),
      title: `turns back: ${turn.edge[0]}–${turn.edge[1]} blocked`,
    }).addTo(group);
  }
  try {
    const withPlugin = await polylineDecorator();
    const coords = feature.geometry.coordinates.map(([lon, lat]) => [lat, lon]);
    withPlugin.polylineDecorator(coords, {
      patterns: [{ offset: 40, repeat: 110, symbol: withPlugin.Symbol.arrowHead({ pixelSize: 11, pathOptions: { pane: "route", color: COLOURS.route, fillOpacity: 1, weight: 0, className: "route-arrow" } }) }],
    }).addTo(group);
  } catch (error) {
    console.warn(error.message);
  }
  return line;
}

// Several branches at once (the worlds a decision still allows): a faint purple halo under the
// passages, so their colours read through.
export function drawHalo(features) {
  const group = lakeMap.group("halo", { pane: "halo" });
  for (const f of features) {
    L.geoJSON(f, { pane: "halo", interactive: false, style: { color: COLOURS.route, weight: 9, opacity: 0.22, className: "halo" } }).addTo(group);
  }
}

// Where a branch samples each target first: target id -> 1, 2, ...
export function visitOrder(feature, instance) {
  const targets = new Set(instance.targets.map(String));
  const order = new Map();
  for (const node of feature.properties.route || []) {
    const id = String(node);
    if (targets.has(id) && !order.has(id)) order.set(id, order.size + 1);
  }
  return order;
}

// Legend swatches, drawn as the map draws them.
export const swatch = {
  line: (colour, { dashed = false, width = 4, halo = false, backdrop = false } = {}) =>
    h("i", { class: `swatch line${dashed ? " dashed" : ""}${backdrop ? " backdrop" : ""}`, style: `--c: ${colour}; --w: ${width}px;${halo ? " opacity: .35;" : ""}` }),
  ramp: () => h("i", { class: "swatch ramp" }),
  water: () => h("i", { class: "swatch water" }),
  area: () => h("i", { class: "swatch area" }),
  marker: (kind, text = "") => h("i", { class: `swatch marker ${kind}` }, text),
  boat: () => h("i", { class: "swatch boat" }),
};

// The overlays of the imagery run a graph was built on, when it was built on one.
// A graph of a lake study (or a lake job) has no run: its own water overlay, on its bounds.
export async function showGraphImagery(graph) {
  if (graph.imagery_run_id) {
    await lakeMap.showRun(await api.get(`/v1/imagery-runs/${graph.imagery_run_id}`), { fit: false });
    return;
  }
  const url = `${location.origin}/v1/graphs/${graph.id}/water.png`;
  const water = { file: "water.png", url, bounds: graph.bounds, title: "water probability" };
  await lakeMap.showRun({ overlays: { water } }, { fit: false }).catch(() => {}); // none kept: no picture
}

export async function loadPolicy(policyId) {
  const policy = await api.get(`/v1/policies/${policyId}`);
  // What the policy names, fetched together: one round trip's wait instead of three.
  const [instance, graph, branches] = await Promise.all([
    api.get(`/v1/instances/${policy.instance_id}`).then((row) => row.document),
    policy.graph_id ? api.get(`/v1/graphs/${policy.graph_id}`) : null,
    api.get(`/v1/policies/${policyId}/branches.geojson`).catch((error) => {
      if (error.status !== 409) throw error; // 409: an instance without coordinates
      return null;
    }),
  ]);
  return { policy, instance, graph, branches };
}

// Fit the view to the graph, else to the instance's nodes.
export function fitLake(graph, instance) {
  if (graph) return lakeMap.fitBbox(graph.bounds);
  const placed = instance.nodes.filter((n) => n.lon !== undefined && n.lon !== null);
  if (placed.length) lakeMap.map.fitBounds(placed.map((n) => [n.lat, n.lon]), { padding: [40, 40], maxZoom: 16 });
}

// An instance's edges as straight lines, for instances that came without a lake graph.
export function instanceGeojson(instance) {
  const where = new Map(instance.nodes.filter((n) => n.lon !== undefined && n.lon !== null).map((n) => [String(n.id), [n.lon, n.lat]]));
  const features = instance.edges
    .filter((e) => where.has(String(e.u)) && where.has(String(e.v)))
    .map((e) => ({
      type: "Feature",
      geometry: { type: "LineString", coordinates: [where.get(String(e.u)), where.get(String(e.v))] },
      properties: { u: e.u, v: e.v, p_block: e.p_block || 0, cost_m: e.cost, kind: e.p_block > 0 ? (e.kind || "narrow") : "deterministic" },
    }));
  return { type: "FeatureCollection", features };
}
