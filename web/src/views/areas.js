// Areas: find or draw one; an area's imagery runs (fetch, watch, show) and its missions.

import { api } from "../api.js";
import { h, progressBar, show, toast } from "../dom.js";
import { L, lakeMap } from "../map.js";
import { canPlan, crumbs } from "../state.js";

const panel = () => document.getElementById("panel");

export async function areasView() {
  crumbs(["Areas", "#/"]);
  const list = h("ul", { class: "list", id: "areas" });
  const search = h("input", { type: "search", placeholder: "search by name", "aria-label": "search areas" });
  const outlines = lakeMap.group("areas");
  const drawing = { on: false }; // while a new area is drawn, a click on an outline is a corner

  async function refresh() {
    const q = search.value.trim();
    const areas = await api.get(`/v1/areas${q ? `?q=${encodeURIComponent(q)}` : ""}`);
    outlines.clearLayers();
    const none = q ? `No area's name contains “${q}”.` : "No areas yet: draw one below.";
    show(list, areas.length ? [] : h("li", { class: "muted" }, none));
    for (const area of areas) {
      list.append(h("li", {}, h("a", { href: `#/areas/${area.id}` }, area.name), " ",
        h("span", { class: "muted" }, area.bbox.map((v) => v.toFixed(3)).join(", "))));
      L.geoJSON(area.geometry, { style: { color: "#0b6e99", weight: 2, fillOpacity: 0.05 } })
        .bindTooltip(h("span", {}, area.name)).on("click", () => { if (!drawing.on) location.hash = `#/areas/${area.id}`; })
        .addTo(outlines);
    }
    showImagery(areas.slice(0, 20)).catch((e) => toast(e.message));
    if (areas.length) lakeMap.map.fitBounds(L.geoJSON(areas.map((a) => a.geometry)).getBounds(), { maxZoom: 14 });
  }
  search.addEventListener("input", () => refresh().catch((e) => toast(e.message)));

  const children = [h("h2", {}, "Areas"), search, list];
  if (canPlan()) children.push(newAreaForm(drawing));
  show(panel(), children);
  await refresh();
}

// Each area's newest true-colour composite under its outline: the base a field laptop has
// without internet.
async function showImagery(areas) {
  const group = lakeMap.group("area-imagery", { pane: "imagery" });
  group.clearLayers();
  await Promise.all(areas.map(async (area) => {
    const [run] = await api.get(`/v1/areas/${area.id}/imagery-runs`);
    const entry = run?.overlays?.truecolour;
    if (!entry) return;
    const [west, south, east, north] = entry.bounds;
    const url = await api.blobUrl(new URL(entry.url).pathname);
    L.imageOverlay(url, [[south, west], [north, east]], { pane: "imagery", className: "overlay-truecolour" }).addTo(group);
  }));
}

function newAreaForm(drawing) {
  const name = h("input", { name: "name", required: true, placeholder: "Lake Example, north basin" });
  const bbox = h("input", { name: "bbox", placeholder: "west, south, east, north" });
  const message = h("div");
  const drawn = lakeMap.group("drawing");
  let corner = null;

  function draw() {
    toast("click two opposite corners of the area on the map");
    drawn.clearLayers();
    corner = null;
    drawing.on = true;
    lakeMap.map.off("click");
    lakeMap.map.on("click", (event) => {
      if (!corner) {
        corner = event.latlng;
        L.circleMarker(corner, { radius: 4 }).addTo(drawn);
        return;
      }
      const bounds = L.latLngBounds(corner, event.latlng);
      drawn.clearLayers();
      L.rectangle(bounds, { color: "#0b6e99", weight: 2 }).addTo(drawn);
      bbox.value = [bounds.getWest(), bounds.getSouth(), bounds.getEast(), bounds.getNorth()]
        .map((v) => v.toFixed(5)).join(", ");
      lakeMap.map.off("click");
      drawing.on = false;
    });
  }

  async function create(event) {
    event.preventDefault();
    const values = bbox.value.split(",").map(Number);
    if (values.length !== 4 || values.some(Number.isNaN)) {
      show(message, h("div", { class: "error" }, "bbox: give west, south, east, north in degrees, or draw it on the map"));
      return;
    }
    try {
      const area = await api.post("/v1/areas", { name: name.value.trim(), bbox: values });
      location.hash = `#/areas/${area.id}`;
    } catch (error) {
      show(message, h("div", { class: "error" }, error.message));
    }
  }

  return h("form", { id: "new-area", onsubmit: create },
    h("h3", {}, "New area"),
    h("label", {}, "Name", name),
    h("label", {}, "Bounding box (degrees)", bbox),
    h("div", { class: "row" },
      h("button", { type: "button", class: "quiet", onclick: draw }, "Draw on map"),
      h("button", { type: "submit" }, "Create area")),
    message);
}

export async function areaView(areaId) {
  const area = await api.get(`/v1/areas/${areaId}`);
  crumbs(["Areas", "#/"], [area.name, `#/areas/${areaId}`]);
  const runs = await api.get(`/v1/areas/${areaId}/imagery-runs`);
  const missions = await api.get(`/v1/missions?area_id=${areaId}`);
  L.geoJSON(area.geometry, { style: { color: "#0b6e99", weight: 2, fill: false } }).addTo(lakeMap.group("areas"));
  lakeMap.fitBbox(area.bbox);

  const runList = h("ul", { class: "list", id: "runs" });
  for (const run of runs) {
    const s = run.summary;
    runList.append(h("li", {},
      h("a", { href: "#", onclick: (e) => { e.preventDefault(); lakeMap.showRun(run); } }, `Imagery run ${run.id}`), " ",
      h("span", { class: "muted" }, `${s.scenes_used} of ${s.scenes_found} scenes · years ${run.query.years.join(", ")}`)));
  }
  if (runs.length) await lakeMap.showRun(runs[0]);

  const missionList = h("ul", { class: "list", id: "missions" },
    missions.map((m) => h("li", {}, h("a", { href: `#/missions/${m.id}` }, m.name || `Mission ${m.id}`), " ",
      h("span", { class: "muted" }, `${m.targets.length} targets`))));

  const children = [
    h("h2", {}, area.name),
    area.description ? h("p", {}, area.description) : null,
    h("h3", {}, "Imagery"),
    runs.length ? runList : h("p", { class: "muted" }, "No imagery yet."),
    canPlan() ? imageryForm(areaId) : null,
    h("h3", {}, "Missions"),
    missions.length ? missionList : h("p", { class: "muted" }, "No missions yet."),
    canPlan() && runs.length ? h("a", { class: "button", href: `#/areas/${areaId}/new-mission`, id: "new-mission" }, "New mission") : null,
  ];
  show(panel(), children);
}

function imageryForm(areaId) {
  const years = h("input", { name: "years", value: "2018, 2019, 2020, 2021, 2022" });
  const month = h("input", { name: "month", type: "number", min: 1, max: 12, value: 6 });
  const days = h("input", { name: "days", type: "number", min: 1, max: 366, value: 30 });
  const cloud = h("input", { name: "max_cloud_cover", type: "number", min: 0, max: 100, value: 30 });
  const catalog = h("input", { name: "catalog", placeholder: "optional: a static STAC catalogue on the server" });
  const status = h("div");

  async function fetchImagery(event) {
    event.preventDefault();
    const body = {
      years: years.value.split(",").map((y) => Number(y.trim())).filter(Boolean),
      month: Number(month.value),
      days: Number(days.value),
      max_cloud_cover: Number(cloud.value),
    };
    if (catalog.value.trim()) body.catalog = catalog.value.trim();
    try {
      const job = await api.post(`/v1/areas/${areaId}/imagery-jobs`, body);
      const bar = progressBar();
      show(status, bar.element);
      const done = await api.waitJob(job.id, (j) => bar.update(j));
      if (done.status !== "succeeded") {
        show(status, h("div", { class: "error" }, `imagery job ${done.status}: ${done.error || ""}`));
        return;
      }
      toast(`water probability from ${done.result.scenes_used} scenes`);
      areaView(areaId);
    } catch (error) {
      show(status, h("div", { class: "error" }, error.message));
    }
  }

  return h("details", {}, h("summary", {}, "Fetch imagery"),
    h("form", { id: "imagery", onsubmit: fetchImagery },
      h("label", {}, "Years", years),
      h("div", { class: "row" }, h("label", {}, "Month", month), h("label", {}, "Days", days), h("label", {}, "Max cloud %", cloud)),
      h("label", {}, "Catalogue", catalog),
      h("button", { type: "submit" }, "Fetch imagery"), status));
}
