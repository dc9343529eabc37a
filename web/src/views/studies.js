// Lake studies: start one over a bundled outline set, follow it lake by lake, read its Fig. 8
// table and chart, see the lakes on the map coloured by how much less PCCTP sails than the
// best baseline, and open any lake's policies.

import { api } from "../api.js";
import { h, metres, progressBar, show, toast } from "../dom.js";
import { L, lakeMap } from "../map.js";
import { canPlan, crumbs } from "../state.js";

const panel = () => document.getElementById("panel");

// [key, name, short name for the table, colour]
const METHODS = [
  ["pcctp", "PCCTP-AO*", "PCCTP", "#0b6e99"],
  ["greedy", "greedy", "greedy", "#e67e22"],
  ["tsp", "optimistic TSP", "TSP", "#27ae60"],
  ["cr", "cyclic routing", "CR", "#c0392b"],
];

// How much less PCCTP sails than the best baseline on a lake (mean over its target sets).
const GAIN_BINS = [
  [1000, "#00441b", "over 1 km less"],
  [300, "#238b45", "300 m to 1 km less"],
  [100, "#74c476", "100 to 300 m less"],
  [1, "#c7e9c0", "1 to 100 m less"],
  [-Infinity, "#9aa5b1", "as the best baseline"],
];
const FAILED = "#d33a2c";

function gainColour(gain) {
  if (gain === null || gain === undefined) return FAILED;
  return GAIN_BINS.find(([low]) => gain >= low)[1];
}

export const STUDY_LEGEND = [
  ...GAIN_BINS.map(([, colour, text]) => [h("i", { class: "swatch dot", style: `--c: ${colour}` }), `PCCTP sails ${text}`]),
  [h("i", { class: "swatch dot failed", style: `--c: ${FAILED}` }), "lake failed (click for why)"],
];

export async function studiesView() {
  crumbs(["Areas", "#/"], ["Lake studies", "#/lake-studies"]);
  const studies = await api.get("/v1/lake-studies");
  const list = h("ul", { class: "list", id: "lake-studies" },
    studies.map((s) => h("li", {},
      h("a", { href: `#/lake-studies/${s.id}` }, `Lake study ${s.id}`), " ",
      h("span", { class: "muted" }, `${s.lakes} · ${s.lakes_finished} of ${s.lakes_total} lakes · ${s.status || "no job"}`))));
  show(panel(),
    h("h2", {}, "Lake studies"),
    h("p", { class: "muted" }, "The seed paper's batch evaluation: every lake through imagery, water, graph, "
      + "PCCTP-AO* and three baselines, scored by expected regret against a planner that knows every passage."),
    studies.length ? list : h("p", { class: "muted" }, "No lake studies yet."),
    canPlan() ? newStudyForm() : null);
}

function newStudyForm() {
  const field = (name, value, attributes = {}) => h("input", { name, type: "number", value, ...attributes });
  const lakes = field("max_lakes", 20, { min: 1 });
  const minKm = field("min_km", 1, { min: 0.1, step: 0.1 });
  const maxKm = field("max_km", 10, { min: 0.1, step: 0.1 });
  const sets = field("target_sets", 5, { min: 1, max: 20 });
  const minTargets = field("min_targets", 2, { min: 1, max: 15 });
  const maxTargets = field("max_targets", 10, { min: 1, max: 15 });
  const message = h("div");

  async function start(event) {
    event.preventDefault();
    const body = {
      lakes: "natural-earth-north-america",
      max_lakes: Number(lakes.value),
      min_km: Number(minKm.value),
      max_km: Number(maxKm.value),
      target_sets: Number(sets.value),
      min_targets: Number(minTargets.value),
      max_targets: Number(maxTargets.value),
    };
    try {
      const study = await api.post("/v1/lake-studies", body);
      location.hash = `#/lake-studies/${study.id}`;
    } catch (error) {
      show(message, h("div", { class: "error" }, error.message));
    }
  }

  return h("form", { id: "new-lake-study", onsubmit: start },
    h("h3", {}, "New lake study"),
    h("p", { class: "muted" }, "Over the bundled Natural Earth outlines of North America, with "
      + "Sentinel-2-like scenes rendered from each outline."),
    h("label", {}, "Lakes (at most)", lakes),
    h("div", { class: "row" }, h("label", {}, "Box side from (km)", minKm), h("label", {}, "to (km)", maxKm)),
    h("div", { class: "row" }, h("label", {}, "Target sets", sets), h("label", {}, "Targets from", minTargets), h("label", {}, "to", maxTargets)),
    h("button", { type: "submit" }, "Start study"),
    message);
}

export async function studyView(studyId) {
  crumbs(["Areas", "#/"], ["Lake studies", "#/lake-studies"], [`Lake study ${studyId}`, location.hash]);
  const bar = progressBar();
  const status = h("div", { id: "study-status" });
  const table = h("div", { id: "study-table" });
  const chart = h("canvas", { class: "chart", id: "study-chart" });
  const lakeBox = h("div", { id: "study-lake" });
  const lakeList = h("ul", { class: "list", id: "study-lakes" });
  const downloads = h("div", { class: "row" },
    ...[["csv", "Table (CSV)"], ["parquet", "Table (Parquet)"], ["png", "Figure (PNG)"]].map(([ext, text]) =>
      h("button", { type: "button", class: "quiet", onclick: () => api.download(`/v1/lake-studies/${studyId}.${ext}`, `lake-study-${studyId}.${ext}`).catch((e) => toast(e.message)) }, text)));
  show(panel(),
    h("h2", {}, `Lake study ${studyId}`),
    status,
    h("h3", {}, "Regret against the privileged planner"), table, chart, downloads,
    lakeBox,
    h("h3", {}, "Lakes"), lakeList);
  lakeMap.setLegend(STUDY_LEGEND);

  const outlines = lakeMap.group("study-lakes", { pane: "graph" });
  const dots = lakeMap.group("study-dots", { pane: "nodes" });
  let drawn = -1;
  let chosen = null; // the lake a person clicked: the view is theirs from then on
  let plot = null;
  let timer = null;
  let stopped = false;

  function selectLake(lake, study) {
    chosen = lake.index;
    const rows = lake.sets.map((s) => {
      const best = Math.min(...METHODS.slice(1).map(([m]) => s[`${m}_cost_m`] ?? Infinity));
      return h("tr", {},
        h("td", { class: "num" }, s.targets),
        s.status === "ok"
          ? [h("td", { class: "num" }, metres(s.pcctp_cost_m)), h("td", { class: "num" }, metres(best - s.pcctp_cost_m)),
            h("td", {}, h("a", { href: `#/lake-studies/${study.id}/policies/${s.policy_id}`, class: "open-policy" }, "open policy"))]
          : h("td", { colspan: 3, class: "error" }, s.reason));
    });
    show(lakeBox,
      h("h3", {}, lake.name),
      lake.status === "failed" ? h("div", { class: "error" }, lake.reason) : null,
      lake.sets.length ? h("table", {},
        h("tr", {}, h("th", { class: "num" }, "targets"), h("th", { class: "num" }, "PCCTP sails"), h("th", { class: "num" }, "less than best baseline"), h("th", {}, "")),
        rows) : null);
    if (lake.bbox.length === 4) lakeMap.fitBbox(lake.bbox);
  }

  function drawLakes(study, geojson) {
    outlines.clearLayers();
    dots.clearLayers();
    const byIndex = new Map(study.lakes.map((lake) => [lake.index, lake]));
    for (const feature of geojson.features) {
      const lake = byIndex.get(feature.properties.index);
      if (!lake) continue;
      const colour = gainColour(lake.status === "failed" ? null : lake.gain_m);
      const open = () => selectLake(lake, study);
      const tip = `${lake.name}: ${lake.status === "failed" ? "failed" : `PCCTP sails ${metres(Math.max(0, lake.gain_m))} less`}`;
      L.geoJSON(feature, { pane: "graph", style: { color: colour, weight: 2, fillColor: colour, fillOpacity: 0.45 } })
        .bindTooltip(h("span", {}, tip)).on("click", open).addTo(outlines);
      const [west, south, east, north] = lake.bbox;
      L.circleMarker([(south + north) / 2, (west + east) / 2], {
        pane: "nodes", radius: 6, color: "#fff", weight: 1.5, fillColor: colour, fillOpacity: 1,
        className: `study-lake lake-${lake.status}`,
      }).bindTooltip(h("span", {}, tip)).on("click", open).addTo(dots);
    }
    const boxes = study.lakes.filter((l) => l.bbox.length === 4);
    if (chosen === null && boxes.length) { // every lake finished so far in view
      const bounds = L.latLngBounds(boxes.map((l) => [[l.bbox[1], l.bbox[0]], [l.bbox[3], l.bbox[2]]]).flat());
      lakeMap.map.fitBounds(bounds, { padding: [30, 30] });
    }
    show(lakeList, study.lakes.map((lake) => h("li", {},
      h("a", { href: "#", onclick: (e) => { e.preventDefault(); selectLake(lake, study); } }, lake.name), " ",
      h("span", { class: lake.status === "failed" ? "error-text" : "muted" },
        lake.status === "failed" ? `failed: ${lake.reason}` : `PCCTP sails ${metres(Math.max(0, lake.gain_m))} less than the best baseline`))));
  }

  function drawSummary(summary) {
    const rows = summary.by_targets || [];
    if (!rows.length) {
      show(table, h("p", { class: "muted" }, "No target set solved yet."));
      return;
    }
    show(table, h("table", { id: "fig8" },
      h("tr", {}, h("th", { class: "num" }, "targets"), ...METHODS.map(([, label, short]) => h("th", { class: "num", title: label }, short)), h("th", { class: "num" }, "gain")),
      rows.map((r) => {
        const lowest = Math.min(...METHODS.map(([m]) => r[`${m}_mean_regret_m`]));
        return h("tr", {},
          h("td", { class: "num" }, `${r.targets} (${r.instances})`),
          ...METHODS.map(([m]) => h("td", { class: `num${r[`${m}_mean_regret_m`] === lowest ? " best" : ""}` }, metres(r[`${m}_mean_regret_m`]))),
          h("td", { class: "num", title: `${r.gain_percent}% less travel than ${r.next_best}` }, metres(r.gain_m)));
      })),
    h("p", { class: "muted" }, "Average expected regret in metres of travel over (n) target sets; TSP: "
      + "optimistic TSP, CR: cyclic routing; gain: PCCTP's over the next-best method."));
    const data = {
      labels: rows.map((r) => String(r.targets)),
      datasets: METHODS.map(([m, label, , colour]) => ({ label, data: rows.map((r) => r[`${m}_mean_regret_m`]), borderColor: colour, backgroundColor: colour })),
    };
    if (plot) {
      plot.data = data;
      plot.update("none");
      return;
    }
    plot = new Chart(chart, {
      type: "line",
      data,
      options: {
        animation: false,
        scales: {
          x: { title: { display: true, text: "targets per set" } },
          y: { title: { display: true, text: "average expected regret (m)" }, beginAtZero: true },
        },
      },
    });
  }

  async function refresh() {
    const study = await api.get(`/v1/lake-studies/${studyId}`);
    if (stopped) return;
    const job = study.job;
    bar.update(job || { status: "unknown", progress: 0, message: "" });
    const s = study.summary;
    show(status, bar.element,
      h("dl", { class: "stats" },
        h("dt", {}, "lakes"), h("dd", {}, `${study.lakes_finished} of ${study.lakes_total} (${s.lakes_failed} failed)`),
        h("dt", {}, "target sets"), h("dd", {}, `${s.instances} (${s.exact} solved exactly)`),
        h("dt", {}, "PCCTP lowest"), h("dd", {}, s.by_targets.length ? (s.pcctp_lowest_everywhere ? "at every number of targets" : "not everywhere") : "–"),
        h("dt", {}, "largest gain"), h("dd", {}, s.largest_gain ? `${metres(s.largest_gain.gain_m)} (${s.largest_gain.gain_percent}%) at ${s.largest_gain.targets} targets` : "–")));
    drawSummary(s);
    if (study.lakes_finished !== drawn) {
      drawn = study.lakes_finished;
      drawLakes(study, await api.get(`/v1/lake-studies/${studyId}/lakes.geojson`));
    }
    if (job && !["succeeded", "failed", "cancelled"].includes(job.status)) timer = setTimeout(() => refresh().catch((e) => toast(e.message)), 2000);
  }

  await refresh();
  return () => { stopped = true; clearTimeout(timer); };
}
