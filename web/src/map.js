// The Leaflet map: an offline base (the bundled Natural Earth lakes, then each page's imagery),
// optional online tiles, panes that keep the drawing order, named layer groups and a legend
// that says what the current page draws.

import * as L from "/map/vendor/leaflet/leaflet-src.esm.js";
import { api } from "./api.js";
import { h, show } from "./dom.js";

export { L };

// Drawing order, bottom to top: imagery, base outlines, the branch's halo, the lake graph
// (passage colours stay readable over the halo), the selected route, nodes, the boat.
const PANES = { imagery: 250, basemap: 300, halo: 410, graph: 420, route: 430, nodes: 620, boat: 640 };

class LakeMap {
  constructor() {
    this.map = null;
    this.groups = {};
    this.overlays = {};
    this.control = null;
    this.legend = null;
    this.legendBox = h("div", { class: "legend", id: "legend" });
  }

  init(element, config) {
    this.map = L.map(element, { zoomControl: true }).setView([46.2, 7.05], 13);
    for (const [name, z] of Object.entries(PANES)) this.map.createPane(name).style.zIndex = String(z);
    this.control = L.control.layers({}, {}, { collapsed: false });
    if (config.tile_url) {
      const tiles = L.tileLayer(config.tile_url, { maxZoom: 19, attribution: config.tile_attribution });
      this.control.addBaseLayer(tiles, "online map");
    }
    L.control.scale({ imperial: false }).addTo(this.map);
    this.legend = L.control({ position: "bottomright" });
    this.legend.onAdd = () => this.legendBox;
    this.basemap = L.layerGroup([], { pane: "basemap" }).addTo(this.map);
    this.control.addOverlay(this.basemap, "lakes (Natural Earth)");
    this._syncControl();
    this.map.on("moveend", () => this.refreshBasemap());
    return this.map;
  }

  // The bundled lake outlines of what is in view: a base that needs no internet.
  async refreshBasemap() {
    if (!this.map.hasLayer(this.basemap)) return;
    // Zoomed out, the view spans more than the world (Leaflet repeats it): ask for the world.
    const b = this.map.getBounds();
    const clamp = (v, limit) => Math.min(limit, Math.max(-limit, v));
    const bbox = [clamp(b.getWest(), 180), clamp(b.getSouth(), 90), clamp(b.getEast(), 180), clamp(b.getNorth(), 90)]
      .map((v) => v.toFixed(4)).join(",");
    if (bbox === this.basemapBbox) return;
    this.basemapBbox = bbox;
    let lakes;
    try {
      lakes = await api.get(`/v1/basemap/lakes?bbox=${bbox}`);
    } catch {
      return; // an offline base is a help, not a reason to fail the page
    }
    if (bbox !== this.basemapBbox) return;
    this.basemap.clearLayers();
    L.geoJSON(lakes, {
      pane: "basemap",
      interactive: false,
      style: { color: "#5d8fb8", weight: 1, fillColor: "#a9c8e0", fillOpacity: 0.6 },
    }).addTo(this.basemap);
  }

  // The layer control only when it has something to switch.
  _syncControl() {
    const count = this.control._layers.length;
    if (count > 1 && !this.control._map) this.control.addTo(this.map);
    if (count <= 1 && this.control._map) this.control.remove();
  }

  // A named layer group, created on first use and emptied on request.
  group(name, { pane = undefined, inControl = false, shown = true } = {}) {
    if (!this.groups[name]) {
      this.groups[name] = L.layerGroup([], pane ? { pane } : {});
      if (shown) this.groups[name].addTo(this.map);
      if (inControl) {
        this.control.addOverlay(this.groups[name], inControl === true ? name : inControl);
        this._syncControl();
      }
    }
    return this.groups[name];
  }

  clear(...names) {
    for (const name of names) this.groups[name]?.clearLayers();
  }

  clearAll() {
    for (const [name, group] of Object.entries(this.groups)) {
      group.clearLayers();
      this.control.removeLayer(group);
      group.remove();
      delete this.groups[name];
    }
    this.removeRun();
    this.map.off("click");
    this.setLegend([]);
  }

  // The legend: rows of [swatch element, text]; none hides it.
  setLegend(rows) {
    show(this.legendBox, rows.map(([swatch, text]) => h("div", { class: "legend-row" }, swatch, h("span", {}, text))));
    if (rows.length) this.legend.addTo(this.map);
    else this.legend.remove();
  }

  removeRun() {
    for (const layer of Object.values(this.overlays)) {
      this.control.removeLayer(layer);
      layer.remove();
    }
    this.overlays = {};
    this._syncControl();
  }

  // The run's overlays (true colour under water probability), fitted into view.
  async showRun(run, { fit = true } = {}) {
    this.removeRun();
    // The water-quality indices are in the layer switch, off until asked for.
    const names = ["truecolour", "water", "turbidity", "chlorophyll"].filter((name) => run.overlays[name]);
    const urls = await Promise.all(names.map((name) => api.blobUrl(new URL(run.overlays[name].url).pathname)));
    for (const [i, name] of names.entries()) {
      const entry = run.overlays[name];
      const [west, south, east, north] = entry.bounds;
      const url = urls[i];
      const layer = L.imageOverlay(url, [[south, west], [north, east]], {
        pane: "imagery",
        opacity: name === "water" ? 0.55 : name === "truecolour" ? 1 : 0.85,
        className: `overlay-${name}`,
      });
      if (name === "truecolour" || name === "water") layer.addTo(this.map);
      this.control.addOverlay(layer, entry.title);
      this.overlays[name] = layer;
    }
    this._syncControl();
    const water = run.overlays.water || run.overlays.truecolour;
    if (water && fit) this.fitBbox(water.bounds);
  }

  // Show one of the run's overlays (a water-quality index, say) over the others.
  showOverlay(name) {
    const layer = this.overlays[name];
    if (layer && !this.map.hasLayer(layer)) layer.addTo(this.map);
  }

  fitBbox([west, south, east, north]) {
    this.map.fitBounds([[south, west], [north, east]]);
  }
}

export const lakeMap = new LakeMap();

// Plugins written for a global `L` (Leaflet's UMD build) get a mutable copy of the module.
let decorator = null;
export function polylineDecorator() {
  if (!decorator) {
    window.L = { ...L };
    decorator = new Promise((resolve, reject) => {
      const script = document.createElement("script");
      script.src = "/map/vendor/leaflet-polylinedecorator/leaflet.polylineDecorator.js";
      script.onload = () => resolve(window.L);
      script.onerror = () => reject(new Error("the map's arrow plugin did not load"));
      document.head.append(script);
    });
  }
  return decorator;
}
