// The Leaflet map: optional online base layer, imagery overlays, and named layer groups.

import * as L from "/map/vendor/leaflet/leaflet-src.esm.js";
import { api } from "./api.js";

export { L };

// Blocking probability to colour: deterministic blue, then yellow through red.
export function edgeColour(kind, pBlock) {
  if (!pBlock) return "#1f5fa8";
  const t = Math.min(1, pBlock / 0.6);
  const hue = 50 - 50 * t;
  return `hsl(${hue}, 90%, ${kind === "windy" ? 40 : 45}%)`;
}

export const STATE_COLOUR = { traversable: "#1a9c4a", blocked: "#d33a2c", ambiguous: "#e6a700" };

class LakeMap {
  constructor() {
    this.map = null;
    this.groups = {};
    this.overlays = {};
    this.control = null;
  }

  init(element, config) {
    this.map = L.map(element, { zoomControl: true, preferCanvas: false }).setView([46.2, 7.05], 13);
    this.control = L.control.layers({}, {}, { collapsed: false }).addTo(this.map);
    if (config.tile_url) {
      L.tileLayer(config.tile_url, { maxZoom: 19, attribution: config.tile_attribution }).addTo(this.map);
    }
    L.control.scale({ imperial: false }).addTo(this.map);
    this.legend = L.control({ position: "bottomright" });
    this.legend.onAdd = () => {
      const div = L.DomUtil.create("div", "legend");
      div.innerHTML =
        '<i style="background:#1f5fa8"></i>deterministic<br>' +
        '<i style="background:hsl(50,90%,45%)"></i>low blocking probability<br>' +
        '<i style="background:hsl(0,90%,45%)"></i>high blocking probability<br>' +
        '<i style="background:rgba(230,167,0,.25)"></i>windy open water';
      return div;
    };
    return this.map;
  }

  // A named layer group, created on first use and emptied on request.
  group(name, { inControl = false } = {}) {
    if (!this.groups[name]) {
      this.groups[name] = L.layerGroup().addTo(this.map);
      if (inControl) this.control.addOverlay(this.groups[name], name);
    }
    return this.groups[name];
  }

  clear(...names) {
    for (const name of names) this.groups[name]?.clearLayers();
  }

  clearAll() {
    for (const name of Object.keys(this.groups)) this.groups[name].clearLayers();
    this.map.off("click");
    this.showLegend(false);
  }

  showLegend(shown) {
    if (shown) this.legend.addTo(this.map);
    else this.legend.remove();
  }

  // The run's overlays (true colour under water probability), fitted into view.
  async showRun(run) {
    for (const layer of Object.values(this.overlays)) {
      this.control.removeLayer(layer);
      layer.remove();
    }
    this.overlays = {};
    const order = ["truecolour", "water"];
    for (const name of order) {
      const entry = run.overlays[name];
      if (!entry) continue;
      const [west, south, east, north] = entry.bounds;
      const url = await api.blobUrl(new URL(entry.url).pathname);
      const layer = L.imageOverlay(url, [[south, west], [north, east]], {
        opacity: name === "water" ? 0.55 : 1,
        className: `overlay-${name}`,
      }).addTo(this.map);
      this.control.addOverlay(layer, entry.title);
      this.overlays[name] = layer;
    }
    const water = run.overlays.water || run.overlays.truecolour;
    if (water) {
      const [west, south, east, north] = water.bounds;
      this.map.fitBounds([[south, west], [north, east]]);
    }
  }

  fitBbox([west, south, east, north]) {
    this.map.fitBounds([[south, west], [north, east]]);
  }
}

export const lakeMap = new LakeMap();
