// The mission editor: click to place the start and targets, drag to move, delete; every
// point is checked against the water map (snapped with a warning when on land); save, plan.

import { api } from "../api.js";
import { h, metres, progressBar, show, toast } from "../dom.js";
import { L, lakeMap } from "../map.js";
import { canPlan, crumbs } from "../state.js";

const panel = () => document.getElementById("panel");

function icon(kind, label, check) {
  const extra = !check || check.off_m === 0 ? "" : check.ok ? " moved" : " refused";
  return L.divIcon({
    className: "",
    html: h("div", { class: `marker ${kind}${extra}`, dataset: { kind } }, label),
    iconSize: [22, 22],
    iconAnchor: [11, 11],
  });
}

export async function newMissionView(areaId) {
  const area = await api.get(`/v1/areas/${areaId}`);
  return editor(area, { id: null, area_id: areaId, name: "", start: null, targets: [], graph: {}, solver: {} });
}

export async function missionView(missionId) {
  const mission = await api.get(`/v1/missions/${missionId}`);
  const area = await api.get(`/v1/areas/${mission.area_id}`);
  return editor(area, mission);
}

async function editor(area, mission) {
  crumbs(["Areas", "#/"], [area.name, `#/areas/${area.id}`],
    [mission.id ? mission.name || `Mission ${mission.id}` : "New mission", location.hash]);
  const runs = await api.get(`/v1/areas/${area.id}/imagery-runs`);
  if (!runs.length) {
    show(panel(), h("h2", {}, "No imagery"), h("p", {}, "Fetch imagery for this area first."));
    return;
  }
  const run = runs[0];
  await lakeMap.showRun(run);

  const points = { start: mission.start, targets: mission.targets.map((t) => [...t]) };
  let checks = [];
  const markers = lakeMap.group("markers");
  const snaps = lakeMap.group("snaps");
  const name = h("input", { name: "name", value: mission.name, placeholder: "June survey" });
  const warnings = h("div", { id: "warnings" });
  const status = h("div", { id: "status" });
  const plans = h("ul", { class: "list", id: "plans" });
  const editable = canPlan();

  function all() {
    return points.start ? [points.start, ...points.targets] : [...points.targets];
  }

  function label(i) {
    return points.start && i === 0 ? "start" : `target ${points.start ? i : i + 1}`;
  }

  function draw() {
    markers.clearLayers();
    snaps.clearLayers();
    all().forEach((point, i) => {
      const isStart = points.start && i === 0;
      const t = points.start ? i : i + 1;
      const check = checks[i];
      const marker = L.marker([point[1], point[0]], {
        draggable: editable,
        icon: icon(isStart ? "start" : "target", isStart ? "S" : String(t), check),
        title: label(i),
      }).addTo(markers);
      marker.on("dragend", () => {
        const { lat, lng } = marker.getLatLng();
        if (isStart) points.start = [lng, lat];
        else points.targets[t - 1] = [lng, lat];
        update();
      });
      if (editable) {
        marker.bindPopup(() => h("div", {}, h("div", {}, label(i)),
          h("button", { class: "danger", onclick: () => { remove(isStart, t - 1); } }, "Delete")));
      }
      if (check && check.snapped && check.off_m > 0) {
        L.polyline([[point[1], point[0]], [check.snapped[1], check.snapped[0]]],
          { color: check.ok ? "#e6a700" : "#d33a2c", dashArray: "4 4", weight: 2 }).addTo(snaps);
      }
    });
  }

  function remove(isStart, index) {
    if (isStart) points.start = null;
    else points.targets.splice(index, 1);
    lakeMap.map.closePopup();
    update();
  }

  // Clicks come faster than answers: only the answer to the newest question is shown.
  let asked = 0;
  async function update() {
    const question = ++asked;
    checks = [];
    draw();
    const list = all();
    let answer = [];
    if (list.length && editable) { // checking points is for those who may move them
      try {
        answer = await api.post(`/v1/imagery-runs/${run.id}/snap`, { points: list, graph: mission.graph });
      } catch (error) {
        toast(error.message);
      }
    }
    if (question !== asked) return;
    checks = answer;
    draw();
    const notes = checks.map((c, i) => (c.off_m === 0 ? null : h("div", { class: c.ok ? "warn" : "error" }, `${label(i)}: ${c.message}`)));
    show(warnings, notes.filter(Boolean));
    show(counts, `${points.start ? "start placed" : "click the map to place the start"} · ${points.targets.length} targets`);
  }

  const counts = h("p", { class: "muted", id: "counts" });
  function place(point) {
    if (!points.start) points.start = point;
    else points.targets.push(point);
    update();
  }
  if (editable) lakeMap.map.on("click", (event) => place([event.latlng.lng, event.latlng.lat]));

  // A point typed as coordinates (from a field sheet, a GPS), as a click would place it.
  const typed = h("input", { name: "lonlat", placeholder: "lon, lat  e.g. 7.0412, 46.2003", "aria-label": "point as lon, lat" });
  const typedError = h("div");
  function addTyped(event) {
    event.preventDefault();
    const parts = typed.value.split(/[\s,;]+/).filter(Boolean).map(Number);
    if (parts.length !== 2 || parts.some((v) => !Number.isFinite(v)) || Math.abs(parts[0]) > 180 || Math.abs(parts[1]) > 90) {
      show(typedError, h("div", { class: "error" }, "give the point as lon, lat in degrees, e.g. 7.0412, 46.2003"));
      return;
    }
    show(typedError);
    typed.value = "";
    place(parts);
  }
  const typedForm = h("form", { class: "row", id: "typed-point", onsubmit: addTyped }, typed, h("button", { type: "submit", class: "quiet" }, "Add point"));

  // Sites the imagery suggests, spread over a water-quality index: shown apart from the
  // targets until the scientist accepts (or moves, then accepts) or drops each.
  const suggested = lakeMap.group("suggestions");
  let suggestions = [];
  const suggestionList = h("div", { id: "suggestions" });
  const indices = [["ndti", "turbidity", "turbidity (NDTI)"], ["ndci", "chlorophyll", "chlorophyll-a (NDCI)"]]
    .filter(([, layer]) => run.overlays[layer]);
  const indexChoice = h("select", { name: "index", "aria-label": "water-quality index" },
    indices.map(([value, , text]) => h("option", { value }, text)));
  const siteCount = h("input", { name: "count", type: "number", min: 1, max: 15, value: 5, size: 3, "aria-label": "how many sites" });

  function drawSuggestions() {
    suggested.clearLayers();
    suggestions.forEach((site, i) => {
      const marker = L.marker([site.lat, site.lon], {
        draggable: editable,
        icon: L.divIcon({ className: "", html: h("div", { class: "marker suggestion", dataset: { kind: "suggestion" } }, `s${i + 1}`), iconSize: [22, 22], iconAnchor: [11, 11] }),
        title: `suggested site s${i + 1}`,
      }).addTo(suggested);
      marker.on("dragend", () => {
        const { lat, lng } = marker.getLatLng();
        Object.assign(site, { lon: lng, lat, moved: true });
        showSuggestions();
      });
      marker.bindPopup(() => h("div", {}, suggestionText(site, i),
        h("div", { class: "row" },
          h("button", { onclick: () => accept(i) }, "Accept"),
          h("button", { class: "quiet", onclick: () => drop(i) }, "Drop"))));
    });
  }

  function suggestionText(site, i) {
    const moved = site.moved ? " (moved: the value is where it was suggested)" : "";
    return `s${i + 1}: ${site.index.toUpperCase()} ${site.value.toFixed(3)}${moved}, for ${Math.round(100 * site.share)} % of the water`;
  }

  function showSuggestions(spread = null) {
    drawSuggestions();
    show(suggestionList, suggestions.length ? [
      spread ? h("p", { class: "muted" }, `Over the lake's sure water the index runs ${spread.p5.toFixed(3)} to ${spread.p95.toFixed(3)} (5th to 95th percentile, median ${spread.p50.toFixed(3)}); most extreme first. Drag a site to move it.`) : null,
      h("ul", { class: "list" }, suggestions.map((site, i) => h("li", {},
        h("span", {}, suggestionText(site, i)), " ",
        h("button", { class: "quiet", onclick: () => accept(i) }, "Accept"), " ",
        h("button", { class: "quiet", onclick: () => drop(i) }, "Drop")))),
      h("button", { id: "accept-all", onclick: () => { while (suggestions.length) accept(0); } }, "Accept all"),
    ] : null);
  }

  function accept(i) {
    const [site] = suggestions.splice(i, 1);
    points.targets.push([site.lon, site.lat]);
    lakeMap.map.closePopup();
    showSuggestions();
    update();
  }

  function drop(i) {
    suggestions.splice(i, 1);
    lakeMap.map.closePopup();
    showSuggestions();
  }

  async function suggest() {
    try {
      const index = indexChoice.value;
      const found = await api.get(`/v1/imagery-runs/${run.id}/sites?count=${Number(siteCount.value) || 5}&index=${index}`);
      suggestions = found.sites.map((site) => ({ ...site, index }));
      lakeMap.showOverlay(index === "ndti" ? "turbidity" : "chlorophyll");
      showSuggestions(found.percentiles);
    } catch (error) {
      show(suggestionList, h("div", { class: "error" }, error.message));
    }
  }

  const suggestForm = indices.length && editable
    ? h("form", { class: "row", id: "suggest", onsubmit: (event) => { event.preventDefault(); suggest(); } },
      indexChoice, siteCount, h("button", { type: "submit", class: "quiet" }, "Suggest sites"))
    : null;

  // A battery's range: every branch of the plan keeps within it (empty: no limit).
  const budget = h("input", { name: "budget_km", type: "number", min: 0.01, step: 0.01, size: 6,
    value: mission.solver && mission.solver.budget_m ? String(mission.solver.budget_m / 1000) : "", placeholder: "no limit" });

  function solverOptions() {
    const options = { ...(mission.solver || {}) };
    const km = Number(budget.value);
    if (budget.value.trim() === "") delete options.budget_m;
    else if (!(km > 0)) throw new Error("the battery budget is a distance in km above 0 (empty: no limit)");
    else options.budget_m = km * 1000;
    return options;
  }

  async function save() {
    if (!points.start || !points.targets.length) throw new Error("place the start and at least one target");
    const body = { area_id: area.id, name: name.value.trim(), start: points.start, targets: points.targets, graph: mission.graph, solver: solverOptions() };
    const saved = mission.id ? await api.put(`/v1/missions/${mission.id}`, body) : await api.post("/v1/missions", body);
    if (!mission.id) {
      mission.id = saved.id;
      history.replaceState(null, "", `#/missions/${saved.id}`);
    }
    return saved;
  }

  async function plan() {
    try {
      await save();
      const job = await api.post(`/v1/missions/${mission.id}/plan-jobs`, { imagery_run_id: run.id });
      const bar = progressBar();
      show(status, bar.element);
      const done = await api.waitJob(job.id, (j) => bar.update(j));
      if (done.status !== "succeeded") {
        show(status, h("div", { class: "error" }, `plan job ${done.status}: ${done.error || ""}`));
        return;
      }
      location.hash = `#/missions/${mission.id}/policies/${done.result.policy_id}`;
    } catch (error) {
      show(status, h("div", { class: "error" }, error.message));
    }
  }

  async function listPlans() {
    if (!mission.id) return;
    const found = await api.get(`/v1/missions/${mission.id}/plans`);
    show(plans, found.map((p) => h("li", {},
      p.policy_id ? h("a", { href: `#/missions/${mission.id}/policies/${p.policy_id}` }, `Policy ${p.policy_id}`) : `Graph ${p.graph_id}`,
      " ", h("span", { class: "muted" }, `${p.status || "no policy"} · expected ${metres(p.expected_cost)} · ${new Date(p.created_at).toLocaleString()}`))));
  }

  show(panel(),
    h("h2", {}, mission.id ? mission.name || `Mission ${mission.id}` : "New mission"),
    editable ? h("p", { class: "muted" }, "Click the map to place the start, then each target. Drag to move; click a marker to delete it.") : null,
    h("label", {}, "Name", name),
    editable ? h("label", {}, "Battery budget (km): every branch within it", budget) : null,
    counts, editable ? [typedForm, typedError] : null, warnings,
    editable ? h("div", { class: "row" },
      h("button", { class: "quiet", id: "save", onclick: () => save().then(() => toast("mission saved")).catch((e) => show(status, h("div", { class: "error" }, e.message))) }, "Save"),
      h("button", { id: "plan", onclick: plan }, "Plan")) : null,
    status,
    suggestForm ? [h("h3", {}, "Sites the imagery suggests"), suggestForm, suggestionList] : null,
    h("h3", {}, "Plans"), plans);
  await update();
  await listPlans();
}
