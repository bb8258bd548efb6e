"""Dissertation-style report of a terrain: tables (Markdown, CSV) and figures (PNG).

`write_report(conn, terrain, out_dir)` writes, into `out_dir`: `summary`, `intervals`,
`bands`, `classification_reference`, `classification_published`, `mann_whitney`, `runs`,
`nrd_runs` (each `.csv` and `.md`; a table without rows is left out and named in the
report), `route_<config>.png` per route configuration, `heading_histograms.png`,
`intervals_<metric>.png` per banded metric, and `report.md`: the overview and the basic
statistics first, then the figures, the other tables, and the per-run tables as linked CSV
appendices (they have a row per run: hundreds in `iia demo`).
"""

from __future__ import annotations

from pathlib import Path

import psycopg
from psycopg.rows import dict_row

from service.attribution import OSM_ATTRIBUTION
from service.errors import InvalidInput
from service.report import figures, tables
from service.stats.bands import BAND_METRICS, VALIDATED_METRICS, published_profile
from service.stats.bands import reference_profile as compute_reference
from service.stats.descriptive import category_statistics
from service.stats.groups import default_groups
from service.terrains import terrain_id


def _terrain(conn: psycopg.Connection, name: str) -> dict[str, object]:
    tid = terrain_id(conn, name)
    with conn.cursor(row_factory=dict_row) as cur:
        cur.execute("SELECT id, name, srid, unit_m, source FROM iia.terrain WHERE id = %s", (tid,))
        row = cur.fetchone()
    assert row is not None
    return dict(row)


def write_report(conn: psycopg.Connection, terrain: str, out_dir: Path) -> list[Path]:
    """Write every table and figure of the report for `terrain`; returns the files written."""
    info = _terrain(conn, terrain)
    tid = int(info["id"])  # type: ignore[call-overload]
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInput(f"cannot create {out}: {exc.strerror}", field="out") from exc
    groups = default_groups(conn, [tid], unions=True)
    if not groups:
        raise InvalidInput(f"terrain {terrain!r} has no runs to report on", field="terrain")
    stat_rows = category_statistics(conn, [tid], groups)
    profiles = [compute_reference(conn, [tid]), published_profile()]
    written: list[Path] = []
    table_list = [
        tables.summary_table(stat_rows),
        tables.interval_table(stat_rows),
        tables.bands_table(profiles),
        *(tables.classification(conn, tid, p) for p in profiles),
        tables.mann_whitney_table(conn, tid, groups, VALIDATED_METRICS),
        *tables.per_run_tables(conn, tid),
    ]
    from service.realism import realism_section  # only when human and generated runs exist

    realism, realism_figs = realism_section(conn, tid, out)
    if realism is not None:
        table_list.append(realism)
    shown = [t for t in table_list if t.rows]
    for t in shown:
        written += tables.write_table(t, out)
    figs = figures.route_figures(conn, info, out)
    figs += figures.heading_histograms(conn, info, out)
    figs += figures.interval_charts(stat_rows, profiles, info, out, BAND_METRICS)
    figs += realism_figs
    written += figs
    index = out / "report.md"
    index.write_text(_index(info, table_list, figs), encoding="utf-8")
    return [*written, index]


#: Tables with a row per run: appendices (CSV, linked), not in report.md.
APPENDICES = ("runs", "nrd_runs")


def _index(info: dict[str, object], table_list: list[tables.Table], figs: list[Path]) -> str:
    """report.md: overview, basic statistics, figures, the other tables, the appendices."""
    by_name = {t.name: t for t in table_list if t.rows}
    parts = [f"# Route realism report – {info['name']}", ""]
    if figures.terrain_is_osm(info):
        parts += [f"Terrain data {OSM_ATTRIBUTION}.", ""]
    runs = by_name.get("runs")
    if runs is not None:
        per: dict[str, int] = {}
        for r in runs.rows:
            per[str(r["category"])] = per.get(str(r["category"]), 0) + 1
        counts = ", ".join(f"{c} {n}" for c, n in sorted(per.items()))
        parts += [f"{len(runs.rows)} runs with observations ({counts}). Sections: basic "
                  "statistics, figures, intervals, bands, classification, tests; every run's "
                  "metrics are in the appendices.", ""]  # fmt: skip
    if "summary" in by_name:
        parts.append(tables.markdown(by_name["summary"]))
    parts += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figs] + [""]
    parts += [tables.markdown(t) for name, t in by_name.items()
              if name != "summary" and name not in APPENDICES]  # fmt: skip
    appendix = [f"- [{name}.csv]({name}.csv) ([Markdown]({name}.md)): {t.title.lower()}, "
                f"{len(t.rows)} rows" for name, t in by_name.items() if name in APPENDICES]  # fmt: skip
    if appendix:
        parts += ["## Appendices", "", *appendix, ""]
    if empty := [t.title for t in table_list if not t.rows]:
        parts += ["No data for: " + "; ".join(empty) + ".", ""]
    return "\n".join(parts) + "\n"
