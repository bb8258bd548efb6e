"""Realism assessment (§5.4.5): a run's metric values against a band profile, the combined
verdict over the validated metrics, the Bonferroni joint assessment (future work 6), and the
classification counts of the dissertation's Tables 5.25–5.33.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import psycopg
from psycopg import sql
from psycopg.rows import dict_row

from service.errors import InvalidInput
from service.jsonsafe import json_float
from service.runs import require_run
from service.stats.bands import (
    BAND_METRICS,
    HUMAN_CATEGORIES,
    VALIDATED_METRICS,
    BandProfile,
    band_profile,
)
from service.stats.groups import category_sort_key
from service.stats.intervals import Approximation


def assess_values(
    values: Mapping[str, float | None],
    profile: BandProfile,
    validated: Sequence[str] = VALIDATED_METRICS,
) -> dict[str, Any]:
    """Per metric: value, band, inside; and the combined verdict over `validated`.

    The verdict is `human` when every validated metric lies in its band, `not human` when one
    lies outside, and `unknown` when none is outside but a value or band is missing.
    """
    metrics = []
    for metric in BAND_METRICS:
        band = profile.bands.get(metric)
        value = values.get(metric)
        inside = None if band is None or value is None else band.contains(float(value))
        metrics.append(
            {
                "metric": metric,
                "value": value,
                "lower": band.lower if band else None,
                "upper": band.upper if band else None,
                "inside": inside,
                "validated": metric in validated,
            }
        )
    judged = [m for m in metrics if m["validated"]]
    inside_count = sum(1 for m in judged if m["inside"] is True)
    outside = [m["metric"] for m in judged if m["inside"] is False]
    unknown = [m["metric"] for m in judged if m["inside"] is None]
    verdict = "not human" if outside else ("unknown" if unknown else "human")
    return {
        "metrics": metrics,
        "validated_metrics": list(validated),
        "validated_inside": inside_count,
        "validated_total": len(judged),
        "outside": outside,
        "unassessed": unknown,
        "verdict": verdict,
    }


def run_metric_row(
    conn: psycopg.Connection, run_id: int, measurement: str = "raw"
) -> dict[str, Any]:
    """A run's metrics as measurement profile `measurement` measures them."""
    tid = require_run(conn, run_id, observed=True)
    with conn.cursor(row_factory=dict_row) as cur:
        # a constant terrain array, not a sub-select, so the function is inlined and the
        # run_id condition reaches its tables
        cur.execute(
            "SELECT * FROM iia_api.terrain_run_metrics(ARRAY[%s]::int[], %s) WHERE run_id = %s",
            (tid, measurement, run_id),
        )
        row = cur.fetchone()
    if row is None:  # observed, but too few samples to measure
        raise InvalidInput(f"run {run_id} has no metrics", field="run_id")
    return dict(row)


def assess_run(
    conn: psycopg.Connection,
    run_id: int,
    profile: str = "published",
    terrain_ids: Sequence[int] | None = None,
    categories: Sequence[str] = HUMAN_CATEGORIES,
    confidence: float = 0.95,
    approximation: Approximation = "auto",
    joint: bool = True,
    measurement: str = "raw",
) -> dict[str, Any]:
    """Assess one stored run; reference bands come from `terrain_ids` (default: its terrain);
    the run and the reference runs as measurement profile `measurement` measures them."""
    row = run_metric_row(conn, run_id, measurement)
    tids = list(terrain_ids) if terrain_ids else [int(row["terrain_id"])]
    prof = band_profile(conn, profile, tids, categories, confidence, approximation, measurement)
    values = {m: json_float(row.get(m)) for m in BAND_METRICS}
    out: dict[str, Any] = {
        "run_id": run_id,
        "terrain_id": row["terrain_id"],
        "category": row["category"],
        "subject": row.get("subject"),
        "source": row.get("source"),
        "measurement": measurement,
        "profile": {k: v for k, v in prof.as_dict().items() if k != "bands"},
        **assess_values(values, prof),
    }
    if joint:
        out["joint"] = joint_assessment(
            conn, values, prof, tids, categories, confidence, approximation, measurement
        )
    return out


def joint_assessment(
    conn: psycopg.Connection,
    values: Mapping[str, float | None],
    profile: BandProfile,
    tids: Sequence[int],
    categories: Sequence[str],
    confidence: float,
    approximation: Approximation,
    measurement: str = "raw",
) -> dict[str, Any]:
    """Bonferroni: every validated metric's band at confidence 1 − α/m, all must hold."""
    m = len(VALIDATED_METRICS)
    per_metric = 1.0 - (1.0 - confidence) / m
    base = {
        "method": "bonferroni",
        "family_confidence": confidence,
        "metrics": m,
        "per_metric_confidence": per_metric,
    }
    if profile.name == "published":
        return {
            **base,
            "available": False,
            "verdict": None,
            "reason": "the published bands have no per-run data to widen; "
            "use the reference profile",
        }
    wide = band_profile(conn, "reference", tids, categories, per_metric, approximation, measurement)
    res = assess_values(values, wide)
    return {
        **base,
        "available": True,
        "verdict": res["verdict"],
        "validated_inside": res["validated_inside"],
        "bands": res["metrics"],
    }


def classification_table(
    conn: psycopg.Connection,
    tids: Sequence[int],
    profile: BandProfile,
    human_categories: Sequence[str] = HUMAN_CATEGORIES,
    measurement: str = "raw",
) -> list[dict[str, Any]]:
    """Counts assessed human / not human per category and metric (Tables 5.25–5.33), plus an
    `all_humans` row over `human_categories` and a `combined` metric (the verdict)."""
    query = sql.SQL(
        "SELECT run_id, category, {} FROM iia_api.terrain_run_metrics(%s::int[], %s)"
    ).format(sql.SQL(", ").join(sql.Identifier(m) for m in BAND_METRICS))
    with conn.cursor(row_factory=dict_row) as cur:
        cur.execute(query, (list(tids), measurement))
        rows = cur.fetchall()
    counts: dict[tuple[str, str], list[int]] = {}

    def add(cat: str, metric: str, inside: bool | None) -> None:
        c = counts.setdefault((cat, metric), [0, 0, 0])  # not human, human, unassessed
        c[2 if inside is None else int(inside)] += 1

    for r in rows:
        res = assess_values({m: json_float(r[m]) for m in BAND_METRICS}, profile)
        cats = [r["category"]] + (["all_humans"] if r["category"] in human_categories else [])
        for cat in cats:
            for m in res["metrics"]:
                add(cat, m["metric"], m["inside"])
            v = res["verdict"]
            add(cat, "combined", None if v == "unknown" else v == "human")
    out: list[dict[str, Any]] = []
    for (cat, metric), (no, yes, unk) in counts.items():
        out.append(
            {
                "metric": metric,
                "category": cat,
                "assessed_non_human": no,
                "assessed_human": yes,
                "unassessed": unk,
            }
        )
    order = {m: i for i, m in enumerate((*BAND_METRICS, "combined"))}

    def key(d: dict[str, Any]) -> tuple[int, tuple[int, str]]:
        cat = str(d["category"])
        return order[str(d["metric"])], (50, "") if cat == "all_humans" else category_sort_key(cat)

    out.sort(key=key)
    return out
