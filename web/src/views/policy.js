// A solved policy: the uncertain passages coloured by blocking probability, the selected
// branch's route (order and direction), the decision tree (click a decision to draw the worlds
// it still allows), the worlds, the baselines, the boats that ran it, exports.

import { api } from "../api.js";
import { h, metres, percent, progressBar, show } from "../dom.js";
import {
  COLOURS, drawGraph, drawHalo, drawNodes, drawRoute, fitLake, instanceGeojson, loadPolicy,
  outcomeKey, pairKey, showGraphImagery, swatch, visitOrder,
} from "../lake.js";
import { lakeMap } from "../map.js";
import { canOperate, crumbs } from "../state.js";

const panel = () => document.getElementById("panel");

function pathCost(path, costs) {
  let total = 0;
  for (let i = 1; i < path.length; i += 1) total += costs.get(pairKey(path[i - 1], path[i])) || 0;
  return total;
}

function names(ids) {
  return ids.length <= 2 ? ids.join(" and ") : `${ids.slice(0, -1).join(", ")} and ${ids.at(-1)}`;
}

export const POLICY_LEGEND = [
  [swatch.ramp(), "uncertain passage: yellow rarely blocked, orange often"],
  [swatch.line(COLOURS.windy, { dashed: true }), "dashed: windy open-water crossing"],
  [swatch.area(), "open water that wind can close"],
  [swatch.line(COLOURS.waterway, { width: 2, backdrop: true }), "sure waterway (all graph edges: layer switch)"],
  [swatch.line(COLOURS.route), "selected branch, arrows the way; #n the order of sampling"],
  [swatch.line(COLOURS.route, { width: 9, halo: true }), "every branch a decision still allows"],
  [swatch.marker("start", "0"), "start; node ids as the decisions name them"],
  [swatch.marker("target", "1"), "target to sample"],
  [swatch.marker("junction", "4"), "end of an uncertain passage"],
  [swatch.water(), "water probability from the imagery, 0 to 1"],
];

export async function policyView(policyId, missionId, studyId = null) {
  // Everything the page needs, asked for at once; the imagery is drawn when it comes.
  const [{ policy, instance, graph, branches }, mission, runs] = await Promise.all([
    loadPolicy(policyId),
    missionId ? api.get(`/v1/missions/${missionId}`) : null,
    api.get(`/v1/executions?policy_id=${policyId}&limit=20`),
  ]);
  // The boats' evidence, drawn when it comes (the page does not wait for it).
  const evidenceBox = h("div", { id: "passages" }, h("p", { class: "muted" }, "loading what the boats found…"));
  const evidence = api.get(`/v1/instances/${policy.instance_id}/passages`)
    .then((passages) => show(evidenceBox, ...passageEvidence(passages)))
    .catch((error) => show(evidenceBox, h("div", { class: "error" }, error.message)));
  const area = mission ? await api.get(`/v1/areas/${mission.area_id}`) : null;
  const from = area ? [[area.name, `#/areas/${area.id}`], [mission.name || `Mission ${mission.id}`, `#/missions/${mission.id}`]]
    : studyId ? [["Lake studies", "#/lake-studies"], [`Lake study ${studyId}`, `#/lake-studies/${studyId}`]] : [];
  crumbs(["Areas", "#/"], ...from, [`Policy ${policyId}`, location.hash]);
  fitLake(graph, instance);
  const imagery = graph ? showGraphImagery(graph) : Promise.resolve();
  const geojson = graph ? graph.geojson : instanceGeojson(instance);
  const sureEdges = geojson.features.filter((f) => f.geometry.type === "LineString" && !(f.properties.p_block > 0)).length;
  drawGraph(geojson, { waterways: sureEdges <= 30 }); // a hundred sure edges are a hairball
  lakeMap.setLegend(POLICY_LEGEND);

  const costs = new Map(instance.edges.map((e) => [pairKey(e.u, e.v), e.cost]));
  const pBlock = new Map(instance.edges.map((e) => [pairKey(e.u, e.v), e.p_block || 0]));
  const targets = new Set(instance.targets.map(String));
  const features = branches ? branches.features : [];
  let selected = null;

  function drawBranches(prefix) {
    lakeMap.clear("halo", "route", "nodes");
    const chosen = features.filter((f) => outcomeKey(f.properties.outcomes).startsWith(prefix));
    selected = chosen.length === 1 ? chosen[0].properties.index : null;
    if (chosen.length === 1) {
      drawRoute(chosen[0]);
      drawNodes(instance, { order: visitOrder(chosen[0], instance) });
    } else {
      drawHalo(chosen);
      drawNodes(instance);
    }
    for (const li of document.querySelectorAll(".worlds li")) li.classList.toggle("selected", Number(li.dataset.index) === selected);
    panel().dataset.selected = selected === null ? "" : String(selected);
    return chosen;
  }

  // A decision: where it sails and what it samples on the way, then the passage it tries.
  function describe(decision, visited) {
    const path = decision.path.map(String);
    const sampled = [...new Set(path.filter((n) => targets.has(n) && !visited.has(n)))];
    sampled.forEach((n) => visited.add(n));
    const length = pathCost(decision.path, costs);
    const sail = length > 0 ? `sail ${metres(length)}${sampled.length ? `, sampling ${names(sampled)}` : ""}` : "";
    return { sail, sampled };
  }

  // How likely the outcomes behind a prefix are: the server's branches carry each leaf's
  // probability under the instance's model (with scenarios, conditioned on the outcomes
  // before), so an attempt's odds are the mass of its blocked side over the mass before it.
  function mass(prefix) {
    return features
      .filter((f) => { const key = outcomeKey(f.properties.outcomes); return !prefix || key === prefix || key.startsWith(`${prefix}|`); })
      .reduce((sum, f) => sum + f.properties.probability, 0);
  }

  // The decision tree, each decision a list item; children: one per outcome.
  function decisionItem(decision, prefix, probability, visited) {
    const { sail } = describe(decision, visited);
    const item = h("li", {});
    const node = h("span", { class: "node", dataset: { prefix } });
    if (decision.attempt) {
      const [a, b] = decision.attempt;
      const before = features.length ? mass(prefix) : 0;
      const blockedKey = prefix + (prefix ? "|" : "") + `${pairKey(a, b)}:blocked`;
      const p = before > 0 ? mass(blockedKey) / before : pBlock.get(pairKey(a, b)) || 0;
      node.append(sail ? `${sail}, then try ${a}–${b} ` : `try ${a}–${b} `, h("span", { class: "tag ambiguous" }, `blocked ${percent(p)}`));
      const toggle = h("span", { class: "toggle", onclick: () => item.classList.toggle("collapsed") }, "▾");
      const key = pairKey(a, b);
      const yes = prefix + (prefix ? "|" : "") + `${key}:traversable`;
      const no = prefix + (prefix ? "|" : "") + `${key}:blocked`;
      item.append(toggle, node, h("ul", {},
        h("li", {}, h("span", { class: "tag traversable" }, `open ${percent(1 - p)}`), h("ul", {}, decisionItem(decision.if_traversable, yes, probability * (1 - p), new Set(visited)))),
        h("li", {}, h("span", { class: "tag blocked" }, `blocked ${percent(p)}`), h("ul", {}, decisionItem(decision.if_blocked, no, probability * p, new Set(visited))))));
    } else {
      const share = features.length ? mass(prefix) : probability;
      node.append(`${sail ? `${sail} and` : ""} finish at the start (${percent(share)} of worlds)`);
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
    h("div", {}, h("b", {}, percent(f.properties.probability)), ` · ${metres(f.properties.cost)} · samples ${names([...visitOrder(f, instance).keys()]) || "nothing"}`),
    h("div", { class: "chips" }, f.properties.outcomes.length
      ? f.properties.outcomes.map((o) => h("span", { class: `tag ${o.state}` }, `${o.edge[0]}–${o.edge[1]} ${o.state === "blocked" ? "blocked" : "open"}`))
      : h("span", { class: "muted" }, "no uncertain passage tried")))));

  const compareBox = h("div", { id: "compare" });
  async function compareBaselines() {
    try {
      const job = await api.post("/v1/comparison-jobs", { instance_id: policy.instance_id });
      const bar = progressBar();
      show(compareBox, bar.element);
      const done = await api.waitJob(job.id, (j) => bar.update(j));
      if (done.status !== "succeeded") throw new Error(`comparison ${done.status}: ${done.error || ""}`);
      showComparison(compareBox, done.result);
      if (done.result.pcctp_independent?.policy) {
        compareBox.append(planContrast(policy.document.root, done.result.pcctp_independent.policy.root, describe, String(instance.start)));
      }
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

  const runList = runs.length
    ? h("ul", { class: "list", id: "executions" }, runs.map((e) => h("li", {},
      h("a", { href: `#/executions/${e.id}` }, `Execution ${e.id}`), ` · ${e.boat} · `,
      h("span", { class: "muted" }, `${e.mode || "no state yet"} · started ${new Date(e.started_at).toLocaleString()}`))))
    : h("p", { class: "muted", id: "executions" }, "No boat has run this policy yet.");

  show(panel(),
    h("h2", {}, `Policy ${policyId}`),
    h("dl", { class: "stats", id: "stats" },
      h("dt", {}, "Expected travel"), h("dd", {}, metres(policy.expected_cost)),
      h("dt", {}, "Lower bound"), h("dd", {}, metres(policy.lower_bound)),
      h("dt", {}, "Status"), h("dd", {}, policy.status),
      h("dt", {}, "Passages"), h("dd", { id: "blocking" }, instance.scenarios
        ? `correlated by ${instance.scenarios.length} scenarios: ${instance.scenarios.map((sc) => `${sc.name} (${percent(sc.weight)})`).join(", ")}`
        : "independent"),
      stats.budget_m ? [h("dt", {}, "Budget"), h("dd", { id: "budget" },
        `every branch within ${metres(stats.budget_m)} (the longest ${metres(stats.longest_branch_m)})${stats.coverage !== null && stats.coverage !== undefined && stats.coverage < 1 - 1e-9 ? `; visits ${percent(stats.coverage)} of the reachable targets` : ""}`)] : null,
      h("dt", {}, "Contingencies"), h("dd", {}, stats.contingencies),
      h("dt", {}, "Depth"), h("dd", {}, stats.depth),
      h("dt", {}, "Solved in"), h("dd", {}, stats.seconds !== undefined ? `${stats.seconds.toFixed(2)} s` : "–")),
    h("h3", {}, "Decisions"),
    h("p", { class: "muted" }, "Click a decision to draw the worlds it still allows; a leaf draws its route."),
    h("ul", { class: "tree", id: "tree" }, decisionItem(policy.document.root, "", 1, new Set([String(instance.start)]))),
    h("h3", {}, "Worlds"), worlds,
    h("h3", {}, "What the boats found"), evidenceBox,
    h("h3", {}, "Against the baselines"),
    h("p", { class: "muted", id: "regret-help" }, "Regret: how much farther a method sails, on average over the worlds, than a clairvoyant planner that knows every passage before it leaves. 0 % is the least any planner can do."),
    h("button", { class: "quiet", id: "compare-button", onclick: compareBaselines }, "Compare with greedy, TSP and cyclic routing"),
    compareBox,
    h("h3", {}, "Boats"), runList,
    h("h3", {}, "Export"), exportRow,
    canOperate() ? executionForm(policyId) : null);
  if (features.length) drawBranches(outcomeKey(features[mostProbable(features)].properties.outcomes));
  else drawNodes(instance);
  await Promise.all([imagery, evidence]);
}

function mostProbable(features) {
  let best = 0;
  features.forEach((f, i) => { if (f.properties.probability > features[best].properties.probability) best = i; });
  return best;
}

const METHODS = {
  pcctp: "PCCTP (this policy)",
  pcctp_independent: "PCCTP, passages taken as independent",
  greedy: "Greedy", tsp: "Optimistic TSP", cr: "Cyclic routing", privileged: "Clairvoyant (bound)",
};
const BAR_COLOURS = { pcctp: COLOURS.route, pcctp_independent: "#d08c2e", privileged: "#c9d3dc" };

function showComparison(box, result) {
  const keys = Object.keys(METHODS).filter((k) => result[k]);
  const rows = keys.map((k) => [METHODS[k], result[k]]);
  const table = h("table", { id: "comparison" },
    h("thead", {}, h("tr", {}, h("th", {}, "Method"), h("th", { class: "num" }, "Expected"), h("th", { class: "num" }, "Regret"))),
    h("tbody", {}, rows.map(([label, r]) => h("tr", {}, h("td", {}, label), h("td", { class: "num" }, metres(r.expected_cost)),
      h("td", { class: "num" }, r.relative_regret === undefined ? "–" : percent(r.relative_regret))))));
  const baselines = ["greedy", "tsp", "cr"].filter((k) => result[k]).map((k) => [METHODS[k], result[k].expected_cost]);
  const verdict = h("p", { id: "verdict" });
  if (result.pcctp && baselines.length) {
    const [name, best] = baselines.reduce((a, b) => (b[1] < a[1] ? b : a));
    const gain = best - result.pcctp.expected_cost;
    verdict.textContent = gain > 0.5
      ? `This policy sails ${metres(gain)} less than the best baseline (${name}), ${percent(gain / best)} of its expected travel.`
      : "Every method ties here: on this lake the uncertain passages do not change the best order of visits.";
  }
  // With scenarios the passages are correlated: what planning as if they were not would cost,
  // judged under the same scenarios.
  const scenarioVerdict = result.pcctp_independent && result.pcctp
    ? h("p", { id: "scenario-verdict" }, scenarioText(result.pcctp, result.pcctp_independent))
    : null;
  const canvas = h("canvas", { class: "chart", id: "comparison-chart" });
  show(box, verdict, scenarioVerdict, table, canvas);
  // eslint-disable-next-line no-undef
  new Chart(canvas, {
    type: "bar",
    data: { labels: rows.map(([l]) => l), datasets: [{ label: "expected travel (m)", data: rows.map(([, r]) => r.expected_cost), backgroundColor: keys.map((k) => BAR_COLOURS[k] || "#8aa1b4") }] },
    options: { animation: false, plugins: { legend: { display: false } }, scales: { y: { beginAtZero: true, title: { display: true, text: "expected travel (m)" } } } },
  });
}

function scenarioText(planned, independent) {
  const extra = independent.expected_cost - planned.expected_cost;
  return extra > 0.5
    ? `The passages are correlated by scenarios. Planning as if they were independent would sail ${metres(extra)} more under the same scenarios (${metres(independent.expected_cost)} against ${metres(planned.expected_cost)}): this policy takes what one passage shows about the others.`
    : "The passages are correlated by scenarios, but here planning as if they were independent gives the same expected travel.";
}

// Two plans side by side, decision by decision along the same outcomes: this policy and
// the one planned as if the passages were independent. The decisions where they part are
// marked (not what follows them), and the first of them said in words.
function planContrast(mine, theirs, describe, start) {
  const sameDecision = (a, b) => Boolean(a && b)
    && a.path.join(",") === b.path.join(",") && String(a.attempt) === String(b.attempt);
  let first = null;

  function step(decision, other, visited, where) {
    const { sail } = describe(decision, visited);
    // `other` is null below a decision where the plans parted: only the parting is marked.
    const differs = other !== null && !sameDecision(decision, other);
    if (differs && first === null) first = { where, text: null };
    const text = decision.attempt
      ? `${sail ? `${sail}, then ` : ""}try ${decision.attempt[0]}–${decision.attempt[1]}`
      : `${sail ? `${sail} and ` : ""}finish at the start`;
    if (differs && first.text === null) first.text = text;
    const item = h("li", {}, h("span", { class: differs ? "node differs" : "node" }, text));
    if (decision.attempt) {
      const follow = (child, mate, label) => h("li", {}, h("span", { class: `tag ${label}` }, label === "blocked" ? "if blocked" : "if open"),
        h("ul", {}, step(child, mate, new Set(visited), `${where}, ${decision.attempt.join("–")} ${label === "blocked" ? "blocked" : "open"}`)));
      const sameAttempt = other && String(other.attempt) === String(decision.attempt);
      item.append(h("ul", {},
        follow(decision.if_traversable, sameAttempt ? other.if_traversable : null, "traversable"),
        follow(decision.if_blocked, sameAttempt ? other.if_blocked : null, "blocked")));
    }
    return item;
  }

  const left = step(mine, theirs, new Set([start]), "at the start");
  const leftFirst = first;
  first = null;
  const right = step(theirs, mine, new Set([start]), "at the start");
  const words = leftFirst === null
    ? "Both plans take the same decisions: here the correlation changes the odds, not the plan."
    : `The plans part ${leftFirst.where}: this policy will ${leftFirst.text}; planned as independent, the boat would ${first.text} (marked below).`;
  return h("div", { id: "plan-contrast" },
    h("h4", {}, "How the plan changes"),
    h("p", { id: "plan-contrast-verdict" }, words),
    h("div", { class: "columns" },
      h("div", {}, h("h5", {}, "This policy (scenarios)"), h("ul", { class: "tree", id: "contrast-mine" }, left)),
      h("div", {}, h("h5", {}, "Passages taken as independent"), h("ul", { class: "tree", id: "contrast-independent" }, right))));
}

const KINDS = { pinch: "narrow passage", windy: "windy crossing" };

// Per uncertain passage: the satellite's estimate, what this policy planned with, and what
// every boat's attempt of it since has made of it (a Beta posterior), with the dates.
function passageEvidence(passages) {
  const seen = passages.filter((p) => p.observations.length);
  const intro = seen.length
    ? `Each boat's attempt of a passage is one observation; the satellite's estimate counts as ${passages[0].prior_strength} of them. A mission planned again on this lake uses the probability "now".`
    : "No boat has attempted these passages yet: the plan uses the satellite's estimates. Each attempt a boat makes will move them.";
  const items = passages.map((p) => {
    const [lo, hi] = p.interval_90;
    const moved = p.history.map((x) => percent(x)).join(" → ");
    return h("li", { dataset: { edge: `${p.u}-${p.v}` } },
      h("div", {}, h("b", {}, `${p.u}–${p.v}`), KINDS[p.kind] ? ` · ${KINDS[p.kind]}` : "", ` · satellite ${percent(p.p_block_satellite)} · planned ${percent(p.p_block_planned)} · `,
        h("b", {}, `now ${percent(p.p_block_now)}`), h("span", { class: "muted" }, ` (90 %: ${percent(lo)}–${percent(hi)})`)),
      p.observations.length
        ? h("div", { class: "muted" }, `${p.blocked} blocked, ${p.open} open; moved ${moved}`)
        : null,
      p.observations.length
        ? h("div", { class: "observations" }, p.observations.map((o) => h("div", { class: "observation" },
          h("span", { class: `tag ${o.outcome}` }, o.outcome === "blocked" ? "blocked" : "open"),
          ` ${new Date(o.observed_at).toLocaleDateString()} · ${o.season} · `,
          o.execution_id ? h("a", { href: `#/executions/${o.execution_id}` }, `execution ${o.execution_id}`) : "")))
        : null);
  });
  return [
    h("p", { class: "muted" }, intro),
    passages.length ? h("ul", { class: "list", id: "passage-list" }, items) : h("p", { class: "muted" }, "This instance has no uncertain passage."),
  ];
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
