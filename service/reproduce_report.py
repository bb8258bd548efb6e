"""The text of `iia reproduce ut2004`: the set-up, the published and the reproduced band
shares side by side, how the IIA* routes ended, and the hints those endings call for."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from service.metric_catalogue import BY_NAME, label
from service.reproduce import ALL_FOUR
from service.stats.bands import BAND_METRICS

#: Per way of ending: how many routes, how many at once (`service.reproduce.route_endings`).
Endings = Mapping[str, Mapping[str, int]]
#: The endings (`service.reproduce.ENDINGS`) in the text's words.
ENDING_TEXT = {
    "in_sight": "the destination in view within TD",
    "reached": "an exploring segment reaching the destination",
    "no_candidate": "no candidate left (A* to the destination)",
    "widen_cap": "the widening cap (A* to the destination)",
    "segment_cap": "the segment cap (A* to the destination)",
    "patience": "patience (A* to the destination)",
}


def endings_line(endings: Endings) -> str:
    """The endings as one sentence of the text report."""
    parts = [
        f"{e['runs']} with {ENDING_TEXT.get(name, name)}"
        + (f" ({e['at_once']} at once)" if e["at_once"] else "")
        for name, e in endings.items()
        if e["runs"]
    ]
    once = any(e["at_once"] for e in endings.values())
    return (
        "IIA* routes ended: "
        + ", ".join(parts)
        + ("; at once: the first segment was the final A*, so the route is its pair's A* route"
           if once else "")
        + "."
    )  # fmt: skip


def _a_quarter_at_once(endings: Endings, ending: str, runs: int) -> int | None:
    """How many routes ended with `ending` at once, when they are at least a quarter of them."""
    n = endings.get(ending, {}).get("at_once", 0)
    return n if runs and n >= 0.25 * runs else None


def blind_hint(endings: Endings, runs: int, terrain: str) -> str | None:
    """When at least a quarter of the IIA* routes found no candidate in sight at their start:
    that a navmesh's walkable area may hide the candidates, and the load option for it."""
    blind = _a_quarter_at_once(endings, "no_candidate", runs)
    return None if blind is None else (
        f"{blind} of {runs} routes found no candidate in sight at their start: on a navmesh"
        " terrain the walkable area may hide the candidates; `iia load navmesh --terrain"
        f" {terrain} --sight-gap W --replace FILE` reloads it with a sight gap"
        ' (docs/navmesh.md, "The sight gap").'
    )  # fmt: skip


def near_hint(endings: Endings, runs: int, td: float) -> str | None:
    """When at least a quarter of the IIA* routes had the destination in view at their start:
    that their pairs lie within TD, so those routes are A*'s, and what gives them room."""
    near = _a_quarter_at_once(endings, "in_sight", runs)
    return None if near is None else (
        f"{near} of {runs} routes had the destination in view within TD ({td:,.0f} uu) at"
        " their start, so they are their pair's A* route: the map is small for the"
        " experiment; a larger --min-distance, where the map has room, lets IIA* explore."
    )  # fmt: skip


def _cell(inside: int | None, total: int | None) -> str:
    if inside is None or not total:
        return "—"
    return f"{inside}/{total} ({100.0 * inside / total:.0f} %)"


def params_line(p: Mapping[str, Any]) -> str:
    """The IIA* parameters of the experiment, and its two rules, in a sentence."""
    by = {"distance": "its distance alone", "sight": "its distance and a clear sight line"}
    return (
        f"IIA*: TD {p['td']:,.0f}, FOV {p['fov_deg']:g}°, RL {p['rl']:,.0f}, INC {p['inc']:,.0f}"
        f" uu; no candidate: {p['no_candidate']}; the destination is in view by"
        f" {by.get(p['td_check'], p['td_check'])}."
    )


def report_lines(result: Mapping[str, Any]) -> list[str]:
    """The experiment as plain text: the set-up, then per metric the published and the
    reproduced shares inside the band for IIA* and BOT."""
    lo, hi = result["window_uu"]["used"]
    iia, bot = result["categories"]["IIA"], result["categories"]["BOT"]
    st = result["starts"]
    lines = [
        f"Terrain {result['terrain']}: {len(result['pairs'])} pairs {lo:,.0f}-{hi:,.0f} uu apart"
        f" (largest component: {result['component_navpoints']:,} navpoints; starts: "
        + (
            f"on the perimeter, {st['navpoints']:,} navpoints within {st['farthest_from_hull_uu']:,.0f}"
            " uu of the convex hull's boundary),"
            if st["rule"] == "perimeter"
            else "any navpoint),"
        )
        + f" {result['seeds_per_pair']} IIA* seeds per pair, A* once per pair; seed {result['seed']}.",
        f"Runs: {iia['runs']} {iia['category']}, {bot['runs']} {bot['category']}"
        + ("" if result["kept"] else " (discarded)")
        + f"; followed by the {result['follow']['locomotion']['model']} walker"
        + "; bands: published (Hanold 2013, §5.4).",
        params_line(result["params"]),
        "",
    ]
    header = ("metric", "band", "IIA published", "IIA reproduced", "BOT published",
              "BOT reproduced")  # fmt: skip
    table: list[tuple[str, ...]] = [header]
    bands = {b["metric"]: b for b in result["bands"]}
    for key in (*BAND_METRICS, ALL_FOUR):
        row = [label(key) if key in BY_NAME else "all four", ""]
        if key in bands:
            row[1] = f"{bands[key]['lower']:g}-{bands[key]['upper']:g}"
        for cat in (iia, bot):
            c = cat["bands"][key]
            pub = c["published"]
            row.append(_cell(pub["inside"], pub["total"]) if pub else "—")
            row.append(_cell(c["inside"], c["inside"] + c["outside"]))
        table.append(tuple(row))
    widths = [max(len(r[i]) for r in table) for i in range(len(header))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip() for r in table]
    if "endings" in iia:
        lines += ["", endings_line(iia["endings"])]
        for hint in (
            near_hint(iia["endings"], iia["runs"], result["params"]["td"]),
            blind_hint(iia["endings"], iia["runs"], result["terrain"]),
        ):
            if hint:
                lines.append(hint)
    lines += [
        "",
        "Published: IIA* Tables 6.2-6.8 (37 runs), BOT Tables 5.25-5.33 (6 runs); the"
        " dissertation prints no IIA* MCDD and no all-four count. Shares are of the assessed"
        " runs.",
    ]
    return lines
