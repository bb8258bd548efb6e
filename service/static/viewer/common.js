/* Shared by the viewer and the Turing sheet page: API calls, the terrain's map frame
   (projection, vector tiles, optional OSM backdrop), colours and formatting.
   Everything is drawn in the terrain's own coordinates (SRID 0: a planar frame). */
"use strict";

const IIA = (() => {
  const KEY_STORE = "iia-api-key";

  /* Distinct route colours (S. Trubetskoy's 20 distinct colours, most distinct first). */
  const PALETTE = [
    "#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6",
    "#9a6324", "#800000", "#469990", "#000075", "#808000", "#bfef45", "#dcbeff",
    "#ffe119", "#aaffc3", "#fabed4", "#a9a9a9", "#ffd8b1", "#000000",
  ];
  const CATEGORY_COLORS = {
    H1: "#1f77b4", H2: "#17becf", H3: "#2ca02c", H4: "#9467bd",
    IIA: "#d62728", BOT: "#111111",
  };
  const CATEGORY_LABELS = { IIA: "IIA*", BOT: "A* (BOT)" };

  function categoryColor(cat, k) {
    return CATEGORY_COLORS[cat] || PALETTE[(7 + k) % PALETTE.length];
  }

  function el(tag, attrs, ...children) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v === undefined || v === null || v === false) continue;
      if (k === "class") e.className = v;
      else if (k === "text") e.textContent = v;
      else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
      else if (k === "dataset") Object.assign(e.dataset, v);
      else e.setAttribute(k, v === true ? "" : v);
    }
    for (const c of children) {
      if (c === null || c === undefined) continue;
      e.append(c instanceof Node ? c : document.createTextNode(String(c)));
    }
    return e;
  }

  function apiKey() {
    return localStorage.getItem(KEY_STORE) || "";
  }

  function setApiKey(v) {
    if (v) localStorage.setItem(KEY_STORE, v);
    else localStorage.removeItem(KEY_STORE);
  }

  /* fetch JSON; an error body of the service becomes an Error with its message */
  async function api(path, opts = {}) {
    const headers = { Accept: "application/json", ...(opts.headers || {}) };
    if (opts.body !== undefined) headers["Content-Type"] = "application/json";
    if (opts.write && apiKey()) headers["X-API-Key"] = apiKey();
    const resp = await fetch(path, {
      method: opts.method || (opts.body !== undefined ? "POST" : "GET"),
      headers,
      body: opts.body !== undefined ? JSON.stringify(opts.body) : undefined,
    });
    const text = await resp.text();
    let data = null;
    try { data = text ? JSON.parse(text) : null; } catch (_) { data = text; }
    if (!resp.ok) {
      const msg = data && data.error ? data.error.message : `HTTP ${resp.status}`;
      const err = new Error(msg);
      err.status = resp.status;
      err.body = data;
      throw err;
    }
    return data;
  }

  function fmt(v, digits = 5) {
    if (v === null || v === undefined || Number.isNaN(v)) return "–";
    if (typeof v !== "number") return String(v);
    if (Number.isInteger(v)) return String(v);
    if (Math.abs(v) >= 10 ** digits) return v.toFixed(0);
    return String(Number(v.toPrecision(digits)));
  }

  /* The terrain's projection: proj4 text when georeferenced, else its own planar frame
     (metres per unit from unit_m, so the scale bar reads in metres). */
  function projection(view) {
    const grid = view.tiles.grid;
    const extent = [grid[0], grid[1], grid[0] + grid[2], grid[1] + grid[2]];
    if (view.srid && view.proj4 && window.proj4) {
      const code = "EPSG:" + view.srid;
      if (!proj4.defs(code)) proj4.defs(code, view.proj4);
      ol.proj.proj4.register(proj4);
      const p = ol.proj.get(code);
      if (!p.getExtent()) p.setExtent(extent);
      return p;
    }
    return new ol.proj.Projection({
      code: "IIA-TERRAIN:" + view.name,
      units: "m",
      metersPerUnit: view.unit_m,
      extent,
    });
  }

  const STYLES = {
    reachspec: new ol.style.Style({ stroke: new ol.style.Stroke({ color: "#8c96a0", width: 1 }) }),
    oneway: new ol.style.Style({
      stroke: new ol.style.Stroke({ color: "#8c96a0", width: 1, lineDash: [4, 3] }),
    }),
    navpoint: new ol.style.Style({
      image: new ol.style.Circle({
        radius: 2.5,
        fill: new ol.style.Fill({ color: "#5b6670" }),
      }),
    }),
    obstacle: new ol.style.Style({
      fill: new ol.style.Fill({ color: "rgba(176, 150, 120, 0.55)" }),
      stroke: new ol.style.Stroke({ color: "#8a7560", width: 0.8 }),
    }),
  };

  function tileLayer(view, proj) {
    const g = view.tiles.grid;
    const tileGrid = ol.tilegrid.createXYZ({
      extent: [g[0], g[1], g[0] + g[2], g[1] + g[2]],
      tileSize: view.tiles.tile_px,
      maxZoom: view.tiles.max_zoom,
    });
    const source = new ol.source.VectorTile({
      format: new ol.format.MVT(),
      tileGrid,
      projection: proj,
      url: view.tiles.url.replace("{name}", encodeURIComponent(view.name)),
      attributions: view.attribution ? [view.attribution] : undefined,
    });
    return new ol.layer.VectorTile({
      source,
      style: (f) => {
        const layer = f.get("layer");
        if (layer === "reachspec") return f.get("two_way") === false ? STYLES.oneway : STYLES.reachspec;
        return STYLES[layer];
      },
      zIndex: 1,
    });
  }

  /* OSM raster tiles behind a georeferenced terrain, reprojected into its frame; off until
     the user turns it on (it needs the internet). */
  function backdropLayer(view) {
    if (!view.srid || !view.proj4) return null;
    return new ol.layer.Tile({
      source: new ol.source.OSM({
        attributions: view.backdrop_attribution ? [view.backdrop_attribution] : undefined,
      }),
      visible: false,
      opacity: 0.75,
      zIndex: 0,
    });
  }

  function lineStyle(color, width = 3, dash) {
    return [
      new ol.style.Style({ stroke: new ol.style.Stroke({ color: "rgba(255,255,255,0.9)", width: width + 2.5 }) }),
      new ol.style.Style({ stroke: new ol.style.Stroke({ color, width, lineDash: dash }) }),
    ];
  }

  function marker(shape, color, label) {
    const image = shape === "square"
      ? new ol.style.RegularShape({
        points: 4, radius: 8, angle: Math.PI / 4,
        fill: new ol.style.Fill({ color }), stroke: new ol.style.Stroke({ color: "#fff", width: 2 }),
      })
      : new ol.style.Circle({
        radius: 7, fill: new ol.style.Fill({ color }), stroke: new ol.style.Stroke({ color: "#fff", width: 2 }),
      });
    return new ol.style.Style({
      image,
      text: label ? new ol.style.Text({
        text: label, offsetY: -16, font: "bold 12px sans-serif",
        fill: new ol.style.Fill({ color: "#222" }), stroke: new ol.style.Stroke({ color: "#fff", width: 3 }),
      }) : undefined,
    });
  }

  function extentOf(coords) {
    return ol.extent.boundingExtent(coords.map((c) => [c[0], c[1]]));
  }

  return {
    PALETTE, CATEGORY_COLORS, CATEGORY_LABELS, categoryColor, el, api, apiKey, setApiKey, fmt,
    projection, tileLayer, backdropLayer, lineStyle, marker, extentOf,
  };
})();
