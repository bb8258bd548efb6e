/* A Turing test sheet for a judge: every route on its own small map over the terrain's
   network, all drawn alike, each with a human / not human choice. The page gets only the
   routes' codes and lines (GET /turing/sheets/{id}); answers go to
   POST /turing/sheets/{id}/answers. */
"use strict";

(() => {
  const { el, api } = IIA;
  const $ = (id) => document.getElementById(id);
  const ROUTE_COLOR = "#1f3b8f";
  const maps = [];

  function status(text, isError) {
    $("status").textContent = text || "";
    $("status").className = isError ? "error" : "";
  }

  function routeMap(target, view, proj, coords) {
    const src = new ol.source.Vector();
    src.addFeature(new ol.Feature({ geometry: new ol.geom.LineString(coords), style: IIA.lineStyle(ROUTE_COLOR, 3) }));
    src.addFeature(new ol.Feature({ geometry: new ol.geom.Point(coords[0]), style: IIA.marker("circle", "#1b9e3a") }));
    src.addFeature(new ol.Feature({ geometry: new ol.geom.Point(coords[coords.length - 1]), style: IIA.marker("square", "#c2185b") }));
    const map = new ol.Map({
      target,
      layers: [IIA.tileLayer(view, proj), new ol.layer.Vector({ source: src, style: (f) => f.get("style"), zIndex: 5 })],
      view: new ol.View({ projection: proj }),
      controls: ol.control.defaults.defaults({ rotate: false, attributionOptions: { collapsible: false } })
        .extend([new ol.control.ScaleLine({ units: "metric" })]),
    });
    map.getView().fit(IIA.extentOf(coords), { padding: [25, 25, 45, 25] });
    return map;
  }

  async function start() {
    $("api-key").value = IIA.apiKey();
    $("api-key").addEventListener("change", (e) => IIA.setApiKey(e.target.value.trim()));
    const id = Number(new URLSearchParams(location.search).get("id"));
    try {
      const sheet = await api(`/turing/sheets/${id}`);
      const view = await api(`/terrains/${encodeURIComponent(sheet.terrain)}/view`);
      const proj = IIA.projection(view);
      $("title").textContent = sheet.title;
      document.title = sheet.title;
      if (sheet.instructions) $("instructions").textContent = sheet.instructions;
      for (const r of sheet.routes) {
        const mapDiv = el("div", { class: "minimap" });
        const card = el("div", { class: "card", dataset: { code: r.code } },
          el("h3", { text: `Route ${r.code}` }), mapDiv,
          el("div", { class: "choice" },
            el("label", {}, el("input", { type: "radio", name: r.code, value: "human" }), " human"),
            el("label", {}, el("input", { type: "radio", name: r.code, value: "not" }), " not human")));
        $("routes").append(card);
        maps.push(routeMap(mapDiv, view, proj, r.geometry.coordinates.map((c) => [c[0], c[1]])));
      }
      $("answers").addEventListener("submit", (e) => submit(e, id));
      status("");
    } catch (e) {
      status(e.message, true);
    }
    document.body.dataset.state = "ready";
  }

  async function submit(ev, id) {
    ev.preventDefault();
    const answers = [...document.querySelectorAll(".card")].flatMap((card) => {
      const picked = card.querySelector("input:checked");
      return picked ? [{ code: card.dataset.code, human: picked.value === "human" }] : [];
    });
    if (!answers.length) {
      status("Mark at least one route.", true);
      return;
    }
    document.body.dataset.state = "busy";
    try {
      const r = await api(`/turing/sheets/${id}/answers`, { body: { judge: $("judge").value, answers }, write: true });
      $("done").textContent = `Stored ${r.stored} answers. Thank you, ${r.judge}.`;
      $("submit").disabled = true;
      status("");
    } catch (e) {
      status(e.message, true);
    }
    document.body.dataset.state = "ready";
  }

  window.sheetPage = {
    maps,
    settled: () => Promise.all(maps.map((m) => new Promise((res) => { m.once("rendercomplete", res); m.render(); }))),
  };
  start();
})();
