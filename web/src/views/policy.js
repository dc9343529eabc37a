// A solved policy: the lake graph coloured by blocking probability, the statistics, the
// decision tree (click a decision to draw its branches), the worlds, the baselines, exports.

import { api } from "../api.js";
import { h, metres, percent, progressBar, show } from "../dom.js";
import { L, edgeColour, lakeMap } from "../map.js";
import { canOperate, crumbs } from "../state.js";

const panel = () => document.getElementById("panel");

export function pairKey(a, b) {
  return [String(a), String(b)].sort().join("-");
}

function outcomeKey(outcomes) {
  return outcomes.map((o) => `${pairKey(o.edge[0], o.edge[1])}:${o.state}`).join("|");
}

export function drawGraph(geojson, group, { states = {} } = {}) {
  return L.geoJSON(geojson, {
    filter: (f) => f.geometry.type !== "Point",
    style: (f) => {
      const p = f.properties;
      if (p.kind === "windy_area") return { color: "#e6a700", weight: 0, fillOpacity: 0.18, interactive: false };
      const state = states[pairKey(p.u, p.v)];
      const stateColour = { traversable: "#1a9c4a", blocked: "#d33a2c", ambiguous: "#e6a700" }[state];
      return {
        color: stateColour || edgeColour(p.kind, p.p_block),
        weight: p.p_block > 0 ? 5 : 3,
        opacity: 0.9,
        dashArray: p.kind === "windy" ? "8 6" : null,
        className: `edge edge-${p.kind}`,
      };
    },
    onEachFeature: (f, layer) => {
      const p = f.properties;
      if (p.kind === "windy_area") return;
      const what = p.kind === "deterministic" ? "deterministic" : `${p.kind} · blocked with p = ${percent(p.p_block)}`;
      layer.bindTooltip(h("span", {}, `${p.u}–${p.v} · ${metres(p.cost_m)} · ${what}`), { sticky: true });
    },
  }).addTo(group);
}

export function drawNodes(instance, group, visited = new Set()) {
  const targets = new Set(instance.targets.map(String));
  for (const node of instance.nodes) {
    if (node.lon === undefined) continue;
    const id = String(node.id);
    const kind = id === String(instance.start) ? "start" : targets.has(id) ? (visited.has(id) ? "visited" : "target") : null;
    if (!kind) continue;
    L.marker([node.lat, node.lon], {
      // An element, not an HTML string: node ids come from whoever wrote the instance.
      icon: L.divIcon({ className: "", html: h("div", { class: `marker ${kind}`, dataset: { node: id } }, kind === "start" ? "S" : id), iconSize: [22, 22], iconAnchor: [11, 11] }),
      title: kind === "start" ? "start" : `target ${id}`,
    }).addTo(group);
  }
}

function pathCost(path, costs) {
  let total = 0;
  for (let i = 1; i < path.length; i += 1) total += costs.get(pairKey(path[i - 1], path[i])) || 0;
  return total;
}

// The overlays of the imagery run a graph was built on, when it was built on one.
export async function showGraphImagery(graph) {
  if (graph.imagery_run_id) await lakeMap.showRun(await api.get(`/v1/imagery-runs/${graph.imagery_run_id}`));
}

export async function loadPolicy(policyId) {
  const policy = await api.get(`/v1/policies/${policyId}`);
  const instance = (await api.get(`/v1/instances/${policy.instance_id}`)).document;
  const graph = policy.graph_id ? await api.get(`/v1/graphs/${policy.graph_id}`) : null;
  let branches = null;
  try {
    branches = await api.get(`/v1/policies/${policyId}/branches.geojson`);
  } catch (error) {
    if (error.status !== 409) throw error; // 409: an instance without coordinates
  }
  return { policy, instance, graph, branches };
}

export async function policyView(policyId, missionId) {
  const { policy, instance, graph, branches } = await loadPolicy(policyId);
  const mission = missionId ? await api.get(`/v1/missions/${missionId}`) : null;
  const area = mission ? await api.get(`/v1/areas/${mission.area_id}`) : null;
  crumbs(["Areas", "#/"], ...(area ? [[area.name, `#/areas/${area.id}`], [mission.name || `Mission ${mission.id}`, `#/missions/${mission.id}`]] : []), [`Policy ${policyId}`, location.hash]);
  if (graph) {
    await showGraphImagery(graph);
    drawGraph(graph.geojson, lakeMap.group("graph", { inControl: true }));
    lakeMap.showLegend(true);
  }
  drawNodes(instance, lakeMap.group("nodes"));

  const costs = new Map(instance.edges.map((e) => [pairKey(e.u, e.v), e.cost]));
  const pBlock = new Map(instance.edges.map((e) => [pairKey(e.u, e.v), e.p_block || 0]));
  const features = branches ? branches.features : [];
  const routes = lakeMap.group("branches");
  let selected = null;

  function drawBranches(prefix) {
    routes.clearLayers();
    const chosen = features.filter((f) => outcomeKey(f.properties.outcomes).startsWith(prefix));
    for (const f of chosen) {
      L.geoJSON(f, { style: { color: "#6b2fb3", weight: chosen.length === 1 ? 5 : 3, opacity: chosen.length === 1 ? 0.95 : 0.5 }, interactive: false }).addTo(routes);
    }
    if (chosen.length === 1) selected = chosen[0].properties.index;
    for (const li of document.querySelectorAll(".worlds li")) li.classList.toggle("selected", chosen.length === 1 && Number(li.dataset.index) === selected);
    return chosen;
  }

  // The decision tree, each decision a list item; children: one per outcome.
  function decisionItem(decision, prefix, probability) {
    const length = pathCost(decision.path, costs);
    const item = h("li", {});
    const node = h("span", { class: "node", dataset: { prefix } });
    if (decision.attempt) {
      const [a, b] = decision.attempt;
      const p = pBlock.get(pairKey(a, b)) || 0;
      node.append(`travel ${metres(length)}, then try ${a}–${b} `, h("span", { class: "tag ambiguous" }, `blocked ${percent(p)}`));
      const toggle = h("span", { class: "toggle", onclick: () => item.classList.toggle("collapsed") }, "▾");
      const key = pairKey(a, b);
      const yes = prefix + (prefix ? "|" : "") + `${key}:traversable`;
      const no = prefix + (prefix ? "|" : "") + `${key}:blocked`;
      item.append(toggle, node, h("ul", {},
        h("li", {}, h("span", { class: "tag traversable" }, `open ${percent(1 - p)}`), h("ul", {}, decisionItem(decision.if_traversable, yes, probability * (1 - p)))),
        h("li", {}, h("span", { class: "tag blocked" }, `blocked ${percent(p)}`), h("ul", {}, decisionItem(decision.if_blocked, no, probability * p)))));
    } else {
      node.append(`travel ${metres(length)} and finish at the start (${percent(probability)} of worlds)`);
      item.append(h("span", { class: "toggle" }, "•"), node);
    }
    node.addEventListener("click", (event) => {
      event.stopPropagation();
      for (const n of document.querySelectorAll(".tree .node.selected")) n.classList.remove("selected");
      node.classList.add("selected");
      drawBranches(prefix);
    });
    return item;
  }

  const stats = policy.statistics;
  const worlds = h("ul", { class: "list worlds", id: "worlds" },
    features.map((f) => h("li", {
      dataset: { index: f.properties.index },
      onclick: () => drawBranches(outcomeKey(f.properties.outcomes)),
    },
    h("div", {}, h("b", {}, percent(f.properties.probability)), ` · ${metres(f.properties.cost)}`),
    h("div", {}, f.properties.outcomes.length ? f.properties.outcomes.map((o) => h("span", { class: `tag ${o.state}` }, `${o.edge[0]}–${o.edge[1]}`)) : h("span", { class: "muted" }, "no uncertain passage tried")))));

  const compareBox = h("div", { id: "compare" });
  async function compareBaselines() {
    try {
      const job = await api.post("/v1/comparison-jobs", { instance_id: policy.instance_id });
      const bar = progressBar();
      show(compareBox, bar.element);
      const done = await api.waitJob(job.id, (j) => bar.update(j));
      if (done.status !== "succeeded") throw new Error(`comparison ${done.status}: ${done.error || ""}`);
      showComparison(compareBox, done.result);
    } catch (error) {
      show(compareBox, h("div", { class: "error" }, error.message));
    }
  }

  const exportRow = h("div", { class: "row", id: "exports" },
    h("button", { class: "quiet", onclick: () => api.download(`/v1/policies/${policyId}`, `policy-${policyId}.json`) }, "Policy JSON"),
    features.length ? h("button", { class: "quiet", onclick: () => api.download(`/v1/policies/${policyId}/branches.geojson`, `policy-${policyId}-branches.geojson`) }, "GeoJSON") : null,
    features.length ? h("button", { class: "quiet", id: "export-qgc", onclick: () => {
      const index = selected ?? mostProbable(features);
      api.download(`/v1/policies/${policyId}/branches/${index}/qgc.plan`, `policy-${policyId}-branch-${index}.plan`);
    } }, "QGC .plan (selected branch)") : null);

  show(panel(),
    h("h2", {}, `Policy ${policyId}`),
    h("dl", { class: "stats", id: "stats" },
      h("dt", {}, "Expected travel"), h("dd", {}, metres(policy.expected_cost)),
      h("dt", {}, "Lower bound"), h("dd", {}, metres(policy.lower_bound)),
      h("dt", {}, "Status"), h("dd", {}, policy.status),
      h("dt", {}, "Contingencies"), h("dd", {}, stats.contingencies),
      h("dt", {}, "Depth"), h("dd", {}, stats.depth),
      h("dt", {}, "Solved in"), h("dd", {}, stats.seconds !== undefined ? `${stats.seconds.toFixed(2)} s` : "–")),
    h("h3", {}, "Decisions"),
    h("ul", { class: "tree", id: "tree" }, decisionItem(policy.document.root, "", 1)),
    h("h3", {}, "Worlds"), worlds,
    h("h3", {}, "Against the baselines"),
    h("button", { class: "quiet", id: "compare-button", onclick: compareBaselines }, "Compare with greedy, TSP and cyclic routing"),
    compareBox,
    h("h3", {}, "Export"), exportRow,
    canOperate() ? executionForm(policyId) : null);
  if (features.length) drawBranches(outcomeKey(features[mostProbable(features)].properties.outcomes));
}

function mostProbable(features) {
  let best = 0;
  features.forEach((f, i) => { if (f.properties.probability > features[best].properties.probability) best = i; });
  return best;
}

const METHODS = { pcctp: "PCCTP (this policy)", greedy: "Greedy", tsp: "Optimistic TSP", cr: "Cyclic routing", privileged: "Clairvoyant (bound)" };

function showComparison(box, result) {
  const rows = Object.entries(METHODS).filter(([k]) => result[k]).map(([k, label]) => [label, result[k]]);
  const table = h("table", { id: "comparison" },
    h("thead", {}, h("tr", {}, h("th", {}, "Method"), h("th", { class: "num" }, "Expected"), h("th", { class: "num" }, "Regret"))),
    h("tbody", {}, rows.map(([label, r]) => h("tr", {}, h("td", {}, label), h("td", { class: "num" }, metres(r.expected_cost)),
      h("td", { class: "num" }, r.relative_regret === undefined ? "–" : percent(r.relative_regret))))));
  const canvas = h("canvas", { class: "chart", id: "comparison-chart" });
  show(box, table, canvas);
  // eslint-disable-next-line no-undef
  new Chart(canvas, {
    type: "bar",
    data: { labels: rows.map(([l]) => l), datasets: [{ label: "expected travel (m)", data: rows.map(([, r]) => r.expected_cost), backgroundColor: ["#6b2fb3", "#8aa1b4", "#8aa1b4", "#8aa1b4", "#c9d3dc"] }] },
    options: { animation: false, plugins: { legend: { display: false } }, scales: { y: { beginAtZero: true, title: { display: true, text: "m" } } } },
  });
}

function executionForm(policyId) {
  const boat = h("input", { name: "boat", placeholder: "boat name, e.g. ASV-1" });
  const message = h("div");
  async function startExecution(event) {
    event.preventDefault();
    try {
      const made = await api.post("/v1/executions", { boat: boat.value.trim(), policy_id: policyId });
      location.hash = `#/executions/${made.id}`;
    } catch (error) {
      show(message, h("div", { class: "error" }, error.message));
    }
  }
  return h("form", { onsubmit: startExecution }, h("h3", {}, "Run on a boat"), h("label", {}, "Boat", boat),
    h("button", { type: "submit" }, "Start execution"), message);
}

