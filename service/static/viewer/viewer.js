/* The route viewer: a terrain's network (vector tiles), route planning through the same
   POST /terrains/{name}/routes a script sends, IIA* steps with their visible boxes, stored
   runs with metrics and verdicts, category comparison, and Turing sheets. */
"use strict";

(() => {
  const { el, api, fmt } = IIA;
  const $ = (id) => document.getElementById(id);
  const COMPARE_PER_CATEGORY = 30;
  // The metric catalogue (GET /metrics), fetched once: a run's table shows its statistics in
  // report order, the category comparison averages the validated metrics.
  let catalogue = null;
  async function metricCatalogue() {
    if (!catalogue) {
      const all = (await api("/metrics")).metrics.filter((m) => m.report_order !== null);
      catalogue = all.sort((a, b) => a.report_order - b.report_order);
    }
    return catalogue;
  }
  const metricLabel = (m) => (m.unit === "1" || m.unit === "" ? m.label : `${m.label} (${m.unit})`);

  const state = {
    view: null, proj: null, map: null, layers: {}, colorIndex: 0,
    shown: new Map(), // key → {features, color, label, runId}
    clickEnds: [], segments: null, busy: 0,
  };

  function status(text, isError) {
    const s = $("status");
    s.textContent = text || "";
    s.className = isError ? "error" : "";
  }

  async function busy(fn) {
    state.busy++;
    document.body.dataset.state = "busy";
    try {
      return await fn();
    } catch (e) {
      status(e.message, true);
      console.error(e);
      return undefined;
    } finally {
      if (--state.busy === 0) document.body.dataset.state = "ready";
    }
  }

  function nextColor() {
    return IIA.PALETTE[state.colorIndex++ % IIA.PALETTE.length];
  }

  function unitsLabel() {
    return state.view.unit_m === 1 ? "m" : "uu";
  }

  function metres(v) {
    return v === null || v === undefined ? "–" : `${fmt(v * state.view.unit_m, 4)} m`;
  }

  /* ---------- the map ---------- */

  function vectorLayer(z, style) {
    return new ol.layer.Vector({ source: new ol.source.Vector(), zIndex: z, style });
  }

  function buildMap() {
    if (state.map) state.map.setTarget(null);
    const v = state.view;
    state.proj = IIA.projection(v);
    const L = state.layers;
    L.backdrop = IIA.backdropLayer(v);
    L.tiles = IIA.tileLayer(v, state.proj);
    L.configs = vectorLayer(5, (f) => f.get("style"));
    L.steps = vectorLayer(9, (f) => f.get("style"));
    L.routes = vectorLayer(7, (f) => f.get("style"));
    L.clicks = vectorLayer(10, (f) => f.get("style"));
    const layers = [L.backdrop, L.tiles, L.configs, L.steps, L.routes, L.clicks].filter(Boolean);
    state.map = new ol.Map({
      target: "map",
      layers,
      view: new ol.View({ projection: state.proj }),
      controls: ol.control.defaults.defaults({ attributionOptions: { collapsible: false } })
        .extend([new ol.control.ScaleLine({ units: "metric", bar: true, text: true, minWidth: 120 })]),
    });
    const ext = v.extent || [-1, -1, 1, 1];
    state.map.getView().fit(ext, { padding: [30, 30, 30, 30] });
    state.map.on("pointermove", (e) => {
      const [x, y] = e.coordinate;
      const o = v.origin || [0, 0];
      $("mouse").textContent = `x ${fmt(x, 8)}, y ${fmt(y, 8)} ${unitsLabel()} · ` +
        `${fmt((x - o[0]) * v.unit_m, 5)} m east, ${fmt((y - o[1]) * v.unit_m, 5)} m north of the terrain's south-west corner`;
    });
    state.map.on("singleclick", onMapClick);
    $("backdrop-label").hidden = !L.backdrop;
    $("backdrop").checked = false;
  }

  function drawConfigs(selected) {
    const src = state.layers.configs.getSource();
    src.clear();
    for (const c of state.view.configs) {
      if (selected && c.name !== selected) continue;
      const label = selected ? c.name : null;
      src.addFeature(new ol.Feature({
        geometry: new ol.geom.Point([c.start.x, c.start.y]),
        style: IIA.marker("circle", "#1b9e3a", label ? `start ${label}` : null),
      }));
      src.addFeature(new ol.Feature({
        geometry: new ol.geom.Point([c.destination.x, c.destination.y]),
        style: IIA.marker("square", "#c2185b", label ? "destination" : null),
      }));
    }
  }

  function addLine(key, coords, color, label, opts = {}) {
    const src = state.layers.routes.getSource();
    const prev = state.shown.get(key);
    if (prev) prev.features.forEach((f) => src.removeFeature(f));
    const xy = coords.map((c) => [c[0], c[1]]);
    const f = new ol.Feature({
      geometry: new ol.geom.LineString(xy),
      style: IIA.lineStyle(color, opts.width || 3, opts.dash),
    });
    src.addFeature(f);
    state.shown.set(key, { features: [f], color, label, runId: opts.runId, coords: xy, legend: opts.legend !== false });
    drawLegend();
    return f;
  }

  function removeWhere(pred) {
    const src = state.layers.routes.getSource();
    for (const [k, s] of [...state.shown]) {
      if (pred(k, s)) {
        s.features.forEach((f) => src.removeFeature(f));
        state.shown.delete(k);
      }
    }
    drawLegend();
  }

  function drawLegend() {
    const box = $("legend");
    box.replaceChildren();
    const groups = new Map();
    for (const s of state.shown.values()) {
      if (!s.legend) continue;
      const g = groups.get(s.label) || { color: s.color, n: 0, dash: false };
      g.n++;
      groups.set(s.label, g);
    }
    for (const [label, g] of groups) {
      box.append(el("div", { class: "legend-entry", dataset: { color: g.color } },
        el("span", { class: "swatch", style: `background:${g.color}` }),
        el("span", { text: g.n > 1 && !label.includes("runs") ? `${label} (${g.n})` : label })));
    }
    if (state.shown.size) {
      box.prepend(el("div", { class: "muted" },
        "network: grey; start ●, destination ■"));
    }
  }

  function fitTo(coords) {
    if (!coords.length) return;
    state.map.getView().fit(IIA.extentOf(coords), { padding: [60, 60, 60, 60], maxZoom: 30, duration: 0 });
  }

  /* ---------- terrain ---------- */

  async function openTerrain(name) {
    await busy(async () => {
      status(`loading ${name}…`);
      state.view = await api(`/terrains/${encodeURIComponent(name)}/view`);
      state.shown.clear();
      state.colorIndex = 0;
      buildMap();
      drawConfigs();
      const v = state.view;
      $("terrain-info").textContent = `${v.navpoints} navpoints, ${v.reachspecs} reachspecs, ` +
        `${v.obstacles} obstacles, ${v.route_configs} configurations · ` +
        (v.srid ? `EPSG:${v.srid}` : "planar frame (SRID 0)") + ` · 1 unit = ${v.unit_m} m`;
      fillSelect($("plan-config"), v.configs.map((c) => c.name), null);
      fillSelect($("compare-config"), v.configs.map((c) => c.name), null);
      fillSelect($("run-config"), v.configs.map((c) => c.name), "all");
      fillSelect($("run-category"), v.categories.map((c) => c.category), "all",
        (c) => `${c} (${v.categories.find((x) => x.category === c).runs})`);
      const profiles = await api(`/profiles?terrain=${encodeURIComponent(name)}`);
      fillSelect($("profile"), profiles.map((p) => p.name), "– none –");
      await Promise.all([loadRuns(), loadSheets()]);
      history.replaceState(null, "", `?terrain=${encodeURIComponent(name)}`);
      status("");
    });
  }

  function fillSelect(sel, values, blank, label) {
    sel.replaceChildren();
    if (blank) sel.append(el("option", { value: "", text: blank }));
    for (const v of values) sel.append(el("option", { value: v, text: label ? label(v) : v }));
  }

  /* ---------- planning ---------- */

  function onMapClick(e) {
    if (document.querySelector("input[name=ends]:checked").value !== "click") return;
    if (state.clickEnds.length >= 2) state.clickEnds = [];
    state.clickEnds.push(e.coordinate);
    const src = state.layers.clicks.getSource();
    src.clear();
    state.clickEnds.forEach((c, i) => src.addFeature(new ol.Feature({
      geometry: new ol.geom.Point(c),
      style: IIA.marker(i ? "square" : "circle", i ? "#c2185b" : "#1b9e3a", i ? "destination" : "start"),
    })));
    $("click-ends").textContent = state.clickEnds
      .map((c, i) => `${i ? "destination" : "start"}: ${fmt(c[0], 8)}, ${fmt(c[1], 8)}`).join(" · ") +
      (state.clickEnds.length < 2 ? " — now click the destination" : " (snapped to the nearest navpoint)");
  }

  function routeBody(seed) {
    const body = { algorithm: $("algorithm").value };
    if (document.querySelector("input[name=ends]:checked").value === "config") {
      body.config = $("plan-config").value;
    } else {
      if (state.clickEnds.length < 2) throw new Error("click a start and a destination on the map first");
      const [s, d] = state.clickEnds;
      body.start = { x: s[0], y: s[1] };
      body.destination = { x: d[0], y: d[1] };
    }
    if (body.algorithm === "iia") {
      const params = {};
      for (const input of $("params").querySelectorAll("input")) {
        if (input.value !== "") params[input.name] = Number(input.value);
      }
      if (Object.keys(params).length) body.params = params;
      if ($("profile").value) body.profile = $("profile").value;
      body.seed = seed;
    }
    return body;
  }

  async function plan(ev) {
    ev.preventDefault();
    await busy(async () => {
      const n = body0Seeds();
      const seed0 = Number($("seed").value || 0);
      const url = `/terrains/${encodeURIComponent(state.view.name)}/routes`;
      const bodies = [];
      for (let i = 0; i < n; i++) bodies.push(routeBody(seed0 + i));
      $("request").textContent = bodies.map((b) =>
        `curl -X POST ${location.origin}${url} -H 'Content-Type: application/json' -d '${JSON.stringify(b)}'`).join("\n");
      const all = [];
      for (const [i, body] of bodies.entries()) {
        status(`planning ${i + 1} of ${n}…`);
        const run = await api(url, { body, write: true });
        all.push(run);
        addPlanned(run);
      }
      fitTo(all.flatMap((r) => r.path ? r.path.coordinates : []));
      status(`planned ${all.length} route${all.length > 1 ? "s" : ""}`);
      await loadRuns();
    });
  }

  function body0Seeds() {
    const algo = $("algorithm").value;
    return algo === "iia" ? Math.max(1, Math.min(20, Number($("seeds").value || 1))) : 1;
  }

  function addPlanned(run) {
    const color = nextColor();
    const algo = run.algorithm === "iia" ? "IIA*" : "A*";
    const label = `run ${run.run_id}: ${algo}${run.seed !== null ? ` seed ${run.seed}` : ""}`;
    if (run.path) addLine(`plan:${run.run_id}`, run.path.coordinates, color, label, { runId: run.run_id });
    if (run.route_config) drawConfigs(run.route_config);
    const li = el("li", { dataset: { runId: run.run_id, color } },
      el("span", { class: "swatch", style: `background:${color}` }),
      el("span", { class: "label", text: `${label} · ${metres(run.length)} · ` +
        `${run.segments.length} segment${run.segments.length === 1 ? "" : "s"} · ${fmt(run.timings.total_ms, 3)} ms` }),
      run.algorithm === "iia" ? el("button", { type: "button", text: "steps", onclick: () => showSteps(run.run_id, color) }) : null,
      el("button", { type: "button", text: "details", onclick: () => showRun(run.run_id) }));
    $("planned").append(li);
  }

  /* ---------- IIA* steps ---------- */

  async function showSteps(runId, color) {
    await busy(async () => {
      state.segments = await api(`/runs/${runId}/segments`);
      state.segments.color = color;
      const n = state.segments.segments.length;
      $("steps-panel").open = true;
      $("steps").hidden = false;
      $("step").max = String(Math.max(0, n - 1));
      $("step").value = "0";
      drawStep(0);
    });
  }

  function drawStep(k) {
    const segs = state.segments.segments;
    const src = state.layers.steps.getSource();
    src.clear();
    const s = segs[k];
    if (!s) return;
    const walkedBefore = segs.slice(0, k).flatMap((x) => x.walked);
    if (walkedBefore.length > 1) {
      src.addFeature(new ol.Feature({ geometry: new ol.geom.LineString(walkedBefore), style: IIA.lineStyle("#37474f", 3) }));
    }
    if (s.box) {
      const [x0, y0, x1, y1] = s.box;
      src.addFeature(new ol.Feature({
        geometry: new ol.geom.Polygon([[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]]),
        style: new ol.style.Style({
          fill: new ol.style.Fill({ color: "rgba(33, 150, 243, 0.10)" }),
          stroke: new ol.style.Stroke({ color: "#1565c0", width: 2, lineDash: [6, 4] }),
        }),
      }));
    }
    if (s.path.length > 1) {
      src.addFeature(new ol.Feature({ geometry: new ol.geom.LineString(s.path), style: IIA.lineStyle("#ff9800", 2, [6, 5]) }));
    }
    if (s.walked.length > 1) {
      src.addFeature(new ol.Feature({ geometry: new ol.geom.LineString(s.walked), style: IIA.lineStyle("#e65100", 4) }));
    }
    src.addFeature(new ol.Feature({ geometry: new ol.geom.Point(s.from.xy), style: IIA.marker("circle", "#37474f", "walker") }));
    src.addFeature(new ol.Feature({ geometry: new ol.geom.Point(s.target.xy), style: IIA.marker("square", "#ff9800", s.kind === "final" ? "destination" : "target") }));
    const u = unitsLabel();
    const lines = [
      `Step ${k + 1} of ${segs.length} (${s.kind === "final" ? "final A* to the destination" : "exploring"})`,
      s.heading_deg !== null ? `heading ${fmt(s.heading_deg, 4)}°` : null,
      s.window ? `distance window ${fmt(s.window[0], 5)}–${fmt(s.window[1], 5)} ${u}` : null,
      s.turn_limits_deg ? `turn ${fmt(s.turn_limits_deg[0], 4)}°–${fmt(s.turn_limits_deg[1], 4)}°` : null,
      s.candidate_count !== null ? `${s.candidate_count} candidates in the box${s.rejected ? `, ${s.rejected} without a path in it` : ""}` : null,
      `target ${s.target.navpoint}` + (s.target_distance !== null ? ` at ${fmt(s.target_distance, 5)} ${u}, turn ${fmt(s.target_turn_deg, 4)}°` : ""),
      `walked ${Math.max(0, s.walked.length - 1)} of ${Math.max(0, s.path.length - 1)} steps of its path`,
      s.fallback ? `fallback: ${s.fallback}` : null,
    ].filter(Boolean);
    $("step-info").replaceChildren(...lines.map((t) => el("div", { text: t })));
    fitTo([...(s.box ? [[s.box[0], s.box[1]], [s.box[2], s.box[3]]] : []), ...s.path]);
  }

  /* ---------- stored runs ---------- */

  async function loadRuns() {
    const q = new URLSearchParams({ terrain: state.view.name, limit: "200" });
    if ($("run-category").value) q.set("category", $("run-category").value);
    if ($("run-config").value) q.set("config", $("run-config").value);
    const runs = await api(`/runs?${q}`);
    const list = $("runs");
    list.replaceChildren();
    for (const r of runs) {
      const what = [r.category, r.subject, r.route_config, r.seed !== null ? `seed ${r.seed}` : null,
        r.observations ? "trace" : "no trace"].filter(Boolean).join(" · ");
      list.append(el("li", { dataset: { runId: r.run_id, category: r.category } },
        el("input", { type: "checkbox", class: "pick", value: r.run_id, title: "put on a Turing sheet" }),
        el("span", { class: "label", text: `#${r.run_id} ${what}` }),
        el("button", { type: "button", text: "show", onclick: () => showRun(r.run_id) })));
    }
    if (!runs.length) list.append(el("li", { class: "muted", text: "no runs" }));
  }

  async function showRun(runId) {
    await busy(async () => {
      const [run, track] = await Promise.all([api(`/runs/${runId}`), api(`/runs/${runId}/track`)]);
      const color = nextColor();
      const label = `run ${runId}: ${IIA.CATEGORY_LABELS[run.category] || run.category}${run.subject ? ` ${run.subject}` : ""}`;
      const coords = [];
      if (track.kind === "observed") {
        addLine(`trace:${runId}`, track.geometry.coordinates, color, `${label} (trace)`, { runId });
        coords.push(...track.geometry.coordinates);
      }
      if (run.path) {
        addLine(`plan:${runId}`, run.path.coordinates, color, `${label} (planned${track.kind === "observed" ? ", dashed" : ""})`,
          { runId, dash: track.kind === "observed" ? [8, 6] : undefined, width: track.kind === "observed" ? 2 : 3 });
        coords.push(...run.path.coordinates);
      }
      if (run.route_config) drawConfigs(run.route_config);
      fitTo(coords);
      await runPanel(run, color);
    });
  }

  async function runPanel(run, color) {
    $("run-panel").hidden = false;
    $("run-panel").open = true;
    $("run-title").textContent = `#${run.run_id}`;
    const box = $("run-detail");
    box.replaceChildren(el("div", {},
      el("span", { class: "swatch", style: `background:${color}` }), " ",
      `${run.category} · source ${run.source}` + (run.route_config ? ` · ${run.route_config}` : "") +
      (run.subject ? ` · subject ${run.subject}` : "") + (run.seed !== null ? ` · seed ${run.seed}` : "") +
      (run.length !== null ? ` · planned ${metres(run.length)}` : "")));
    let metrics;
    try {
      metrics = await api(`/runs/${run.run_id}/metrics`);
    } catch (e) {
      box.append(el("p", { class: "muted", text: `No metrics: ${e.message}` }),
        run.path ? el("button", { type: "button", text: "Follow it (make its samples)", onclick: () => follow(run.run_id) }) : null);
      return;
    }
    const table = el("table", { id: "metrics" }, el("tr", {}, el("th", { text: "metric" }), el("th", { text: "value" })));
    for (const m of await metricCatalogue()) {
      if (!(m.name in metrics)) continue;
      table.append(el("tr", {}, el("td", { text: metricLabel(m), title: m.title }),
        el("td", { class: "num", dataset: { metric: m.name, value: String(metrics[m.name]) }, text: fmt(metrics[m.name]) })));
    }
    box.append(el("h4", { text: "Metrics" }), table);
    box.append(el("h4", { text: "Verdict per band profile" }), await verdicts(run.run_id));
  }

  async function verdicts(runId) {
    const profiles = ["published", "reference"];
    const results = await Promise.all(profiles.map((p) =>
      api(`/runs/${runId}/assessment?profile=${p}`).catch((e) => ({ error: e.message }))));
    const table = el("table", { id: "verdicts" });
    table.append(el("tr", {}, el("th", { text: "metric" }),
      ...profiles.map((p) => el("th", { text: `${p} band` }))));
    const metricNames = (results.find((r) => r.metrics) || { metrics: [] }).metrics.map((m) => m.metric);
    for (const m of metricNames) {
      const cells = results.map((r) => {
        if (!r.metrics) return el("td", { class: "muted", text: "–" });
        const x = r.metrics.find((y) => y.metric === m);
        if (!x || x.lower === null) return el("td", { class: "muted", text: "no band" });
        const cls = x.inside ? "inside" : "outside";
        return el("td", { class: cls, text: `${fmt(x.lower, 4)} – ${fmt(x.upper, 4)} ${x.inside ? "✓" : "✗"}` });
      });
      table.append(el("tr", {}, el("td", { text: m + (results[0].metrics && results[0].metrics.find((y) => y.metric === m).validated ? "" : " (not validated)") }), ...cells));
    }
    table.append(el("tr", {}, el("th", { text: "verdict" }), ...results.map((r, i) =>
      el("th", { class: r.verdict === "human" ? "inside" : r.verdict === "not human" ? "outside" : "muted",
        dataset: { profile: profiles[i] }, text: r.error ? r.error : r.verdict }))));
    return table;
  }

  async function follow(runId) {
    await busy(async () => {
      await api(`/runs/${runId}/follow`, { body: { dt_ms: 250 }, write: true });
      await loadRuns();
    });
    await showRun(runId);
  }

  /* ---------- comparing categories ---------- */

  async function compare() {
    await busy(async () => {
      const config = $("compare-config").value;
      const q = new URLSearchParams({ terrain: state.view.name, config, limit: "1000" });
      const runs = (await api(`/runs?${q}`)).filter((r) => r.observations || r.length !== null);
      removeWhere(() => true);
      const byCat = new Map();
      for (const r of runs) {
        if (!byCat.has(r.category)) byCat.set(r.category, []);
        byCat.get(r.category).push(r);
      }
      const cats = [...byCat.keys()].sort();
      const drawn = [];
      const coords = [];
      for (const [k, cat] of cats.entries()) {
        const color = IIA.categoryColor(cat, k);
        const chosen = byCat.get(cat).slice(0, COMPARE_PER_CATEGORY);
        const tracks = await Promise.all(chosen.map((r) => api(`/runs/${r.run_id}/track?max_points=1500`)));
        const label = `${IIA.CATEGORY_LABELS[cat] || cat}: ${chosen.length}${byCat.get(cat).length > chosen.length ? ` of ${byCat.get(cat).length}` : ""} runs`;
        for (const t of tracks) {
          if (!t.geometry) continue;
          addLine(`cmp:${t.run_id}`, t.geometry.coordinates, color, label,
            { runId: t.run_id, width: cat === "BOT" ? 3 : 2, dash: cat === "BOT" ? [8, 5] : undefined });
          coords.push(...t.geometry.coordinates);
        }
        drawn.push({ cat, color, ids: new Set(chosen.map((r) => r.run_id)), n: byCat.get(cat).length });
      }
      drawConfigs(config);
      fitTo(coords);
      const all = await api(`/terrains/${encodeURIComponent(state.view.name)}/metrics`);
      const validated = (await metricCatalogue()).filter((m) => m.validated);
      const table = el("table", { id: "compare-table" }, el("tr", {}, el("th", { text: "category" }),
        el("th", { text: "runs" }), ...validated.map((m) => el("th", { text: `mean ${m.label}`, dataset: { metric: m.name } }))));
      for (const d of drawn) {
        const rows = all.filter((m) => d.ids.has(m.run_id));
        const mean = (k) => {
          const xs = rows.map((r) => r[k]).filter((v) => v !== null && v !== undefined);
          return xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length : null;
        };
        table.append(el("tr", {}, el("td", {}, el("span", { class: "swatch", style: `background:${d.color}` }), ` ${d.cat}`),
          el("td", { class: "num", text: String(d.n) }),
          ...validated.map((m) => el("td", { class: "num", text: fmt(mean(m.name), 4) }))));
      }
      $("compare").replaceChildren(table, el("p", { class: "muted",
        text: `Means over the runs drawn (at most ${COMPARE_PER_CATEGORY} per category) that have samples.` }));
    });
  }

  /* ---------- Turing sheets ---------- */

  async function makeSheet() {
    await busy(async () => {
      const ids = [...document.querySelectorAll("#runs input.pick:checked")].map((c) => Number(c.value));
      const made = await api("/turing/sheets", {
        body: { terrain: state.view.name, run_ids: ids, title: $("sheet-title").value || "Human or not?" },
        write: true,
      });
      $("sheet-made").replaceChildren(el("p", {}, `Sheet ${made.sheet_id} with ${made.routes} routes: `,
        el("a", { href: made.judge_page, target: "_blank", id: "judge-link", text: "the judges' page" })));
      await loadSheets();
    });
  }

  async function loadSheets() {
    const sheets = await api(`/turing/sheets?terrain=${encodeURIComponent(state.view.name)}`);
    $("sheets").replaceChildren(...sheets.map((s) => el("li", { dataset: { sheetId: s.sheet_id } },
      `#${s.sheet_id} ${s.title}: ${s.routes} routes, ${s.judges} judge${s.judges === 1 ? "" : "s"} `,
      el("a", { href: `/viewer/sheet.html?id=${s.sheet_id}`, target: "_blank", text: "judge" }), " ",
      el("button", { type: "button", text: "results", onclick: () => analysis(s.sheet_id) }))));
  }

  async function analysis(id) {
    await busy(async () => {
      const a = await api(`/turing/sheets/${id}/analysis`, { write: true });
      const table = el("table", {}, el("tr", {}, el("th", { text: "category" }), el("th", { text: "routes" }),
        el("th", { text: "answers" }), el("th", { text: "judged human" })));
      for (const c of a.by_category) {
        table.append(el("tr", {}, el("td", { text: `${c.category}${c.human ? " (human)" : ""}` }),
          el("td", { class: "num", text: String(c.routes) }), el("td", { class: "num", text: String(c.responses) }),
          el("td", { class: "num", text: c.judged_human_share === null ? "–" : `${fmt(100 * c.judged_human_share, 3)} %` })));
      }
      $("sheet-analysis").replaceChildren(el("h4", { text: `Sheet ${id}: ${a.judge_count} judges, ${a.trials} answers` }), table,
        el("p", { text: `${fmt(a.percent_correct, 4)} % correct (chance ${100 * a.chance_probability} %); ` +
          `exact binomial p = ${fmt(a.p_two_sided, 3)} (two-sided), ${fmt(a.p_better_than_chance, 3)} (better than chance).` }));
    });
  }

  /* ---------- start ---------- */

  async function start() {
    $("api-key").value = IIA.apiKey();
    $("api-key").addEventListener("change", (e) => IIA.setApiKey(e.target.value.trim()));
    $("terrain").addEventListener("change", (e) => openTerrain(e.target.value));
    $("backdrop").addEventListener("change", (e) => state.layers.backdrop && state.layers.backdrop.setVisible(e.target.checked));
    $("plan-form").addEventListener("submit", plan);
    $("clear-routes").addEventListener("click", () => {
      removeWhere(() => true);
      state.layers.steps.getSource().clear();
      state.layers.clicks.getSource().clear();
      state.clickEnds = [];
      $("planned").replaceChildren();
      drawConfigs();
    });
    $("step").addEventListener("input", (e) => drawStep(Number(e.target.value)));
    $("run-category").addEventListener("change", () => busy(loadRuns));
    $("run-config").addEventListener("change", () => busy(loadRuns));
    $("compare-button").addEventListener("click", compare);
    $("sheet-button").addEventListener("click", makeSheet);
    const terrains = await busy(() => api("/terrains"));
    if (!terrains) return;
    fillSelect($("terrain"), terrains.map((t) => t.name), null);
    const wanted = new URLSearchParams(location.search).get("terrain");
    const name = terrains.some((t) => t.name === wanted) ? wanted : (terrains[0] || {}).name;
    if (!name) {
      status("No terrain yet: load one (iia load navgraph …).");
      document.body.dataset.state = "ready";
      return;
    }
    $("terrain").value = name;
    await openTerrain(name);
    const run = new URLSearchParams(location.search).get("run");
    if (run) await showRun(Number(run));
  }

  /* For scripts and tests: the map, and the screen pixels of a drawn run. */
  window.viewer = {
    state,
    get map() { return state.map; },
    settled() {
      return new Promise((resolve) => {
        state.map.once("rendercomplete", () => resolve(true));
        state.map.render();
      });
    },
    pixelsOf(key) {
      const s = state.shown.get(key);
      return s ? s.coords.map((c) => state.map.getPixelFromCoordinate(c)) : null;
    },
    openTerrain, showRun, showSteps,
  };
  start();
})();
