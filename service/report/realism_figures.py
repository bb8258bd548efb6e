"""The realism figure: human against generated distributions, one panel per compared metric.

Empirical distribution functions (the curves whose largest vertical gap is the KS
distance): the humans in black, each generator in its colour, the humans' tolerance band
(the central 95 % of the human runs) shaded. CD, CCD / SL and HRL are drawn on a
logarithmic axis when they span more than a factor of 20 (NRD R, bounded by 1, never). The legend sits below the panels, so it covers no curve.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from service.metric_catalogue import title as axis_title
from service.realism_stats import FEATURES

COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown")


def _ecdf(values: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    x = np.sort(np.asarray([v for v in values if np.isfinite(v)], dtype=float))
    return x, np.arange(1, len(x) + 1) / max(len(x), 1)


def distribution_figure(
    human: Sequence[Mapping[str, float]],
    generated: Sequence[tuple[str, Sequence[Mapping[str, float]]]],
    found: Mapping[str, Any],
    path: Path,
    *,
    title: str | None = None,
) -> Path:
    """Draw the figure into `path` (PNG); `found` is `compare_generators`' result (its
    tolerance bands and per-generator KS distances label the panels)."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5), layout="constrained")
    bands = found.get("tolerance", {}).get("bands", {})
    ks = {g["generator"]: g["metrics"] for g in found.get("generators", [])}
    for ax, m in zip(axes.ravel(), FEATURES, strict=True):
        hx, hy = _ecdf([r[m] for r in human])
        every = [hx] + [_ecdf([r[m] for r in rows])[0] for _, rows in generated]
        pooled = np.concatenate([e for e in every if len(e)]) if any(len(e) for e in every) else hx
        positive = pooled[pooled > 0]
        spans = len(pooled) and len(positive) == len(pooled) and pooled.max() / pooled.min() > 20
        if m != "nrd_r" and spans:
            ax.set_xscale("log")
        if m in bands:
            lo, hi = bands[m]
            ax.axvspan(lo, hi, color="0.88", zorder=0, label="human tolerance band (95 %)")
        for (label, rows), colour in zip(generated, COLOURS, strict=False):
            x, y = _ecdf([r[m] for r in rows])
            d = ks.get(label, {}).get(m, {}).get("ks")
            name = label if d is None else f"{label} (KS {d:.2f})"
            ax.step(x, y, where="post", color=colour, lw=1.6, label=name)
        ax.step(hx, hy, where="post", color="black", lw=2.4, label=f"humans (n = {len(hx)})")
        ax.set_xlabel(axis_title(m))
        ax.set_ylabel("share of runs ≤ value")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="lower right", framealpha=0.85)
    fig.suptitle(title or "Human and generated runs, metric by metric")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
