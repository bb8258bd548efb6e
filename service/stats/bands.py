"""Human bands (§5.4): from the lowest lower to the highest upper interval bound of the
human categories, computed from stored reference runs per terrain set, or the published
bands of the dissertation as the built-in profile `published`.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from importlib import resources
from typing import Any

import psycopg

from service.errors import InvalidInput
from service.metric_catalogue import BANDED, VALIDATED, interval_method
from service.stats.descriptive import values_by_category
from service.stats.intervals import Approximation, metric_interval

#: The human categories whose intervals span a band by default.
HUMAN_CATEGORIES: tuple[str, ...] = ("H1", "H2", "H3", "H4")
#: Metrics with a band (the catalogue's); MCDD failed validation but is still banded.
BAND_METRICS = BANDED
#: The metrics of the combined verdict (the catalogue's validated metrics).
VALIDATED_METRICS = VALIDATED
PROFILES: tuple[str, ...] = ("published", "reference")


@dataclass(frozen=True)
class Band:
    metric: str
    lower: float
    upper: float
    method: str
    confidence: float | None
    source: str
    #: the per-category intervals the band spans (empty for the published profile)
    intervals: list[dict[str, Any]] = field(default_factory=list)

    def contains(self, value: float) -> bool:
        return self.lower <= value <= self.upper


@dataclass(frozen=True)
class BandProfile:
    name: str
    bands: dict[str, Band]
    description: str
    categories: tuple[str, ...] = ()
    terrain_ids: tuple[int, ...] = ()
    confidence: float | None = None
    missing: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["bands"] = [asdict(b) for b in self.bands.values()]
        return d


def published_profile() -> BandProfile:
    """The dissertation's bands (Hanold 2013, §5.4; copied into service/stats/published_bands.csv)."""
    text = resources.files("service.stats").joinpath("published_bands.csv").read_text("utf-8")
    bands = {}
    for row in csv.DictReader(text.splitlines()):
        bands[row["metric"]] = Band(
            row["metric"],
            float(row["lower"]),
            float(row["upper"]),
            row["interval"],
            0.95,
            f"{row['source']}; {row['note']}",
        )
    return BandProfile(
        "published",
        bands,
        "published human bands of Hanold (2013), §5.4 (UT2004 terrains)",
        HUMAN_CATEGORIES,
        (),
        0.95,
    )


def bands_from_values(
    values: Mapping[str, Mapping[str, Sequence[float]]],
    categories: Sequence[str] = HUMAN_CATEGORIES,
    metrics: Sequence[str] = BAND_METRICS,
    confidence: float = 0.95,
    approximation: Approximation = "auto",
) -> tuple[dict[str, Band], dict[str, str]]:
    """Bands from {category: {metric: values}}; also the metrics that got none, and why."""
    bands: dict[str, Band] = {}
    missing: dict[str, str] = {}
    for metric in metrics:
        intervals = []
        for cat in categories:
            iv = metric_interval(
                metric, values.get(cat, {}).get(metric, []), confidence, approximation
            )
            if iv is not None:
                intervals.append({"category": cat, **iv.as_dict()})
        if not intervals:
            missing[metric] = "no human category has enough runs for an interval"
            continue
        bands[metric] = Band(
            metric,
            min(i["lower"] for i in intervals),
            max(i["upper"] for i in intervals),
            interval_method(metric),
            confidence,
            "stored reference runs of " + ", ".join(i["category"] for i in intervals),
            intervals,
        )
    return bands, missing


def reference_profile(
    conn: psycopg.Connection,
    tids: Sequence[int],
    categories: Sequence[str] = HUMAN_CATEGORIES,
    confidence: float = 0.95,
    approximation: Approximation = "auto",
    metrics: Sequence[str] = BAND_METRICS,
    measurement: str = "raw",
) -> BandProfile:
    """Bands from the stored runs of `categories` on the terrain set `tids` (computed now),
    as measurement profile `measurement` measures them."""
    values = values_by_category(conn, tids, metrics, measurement)
    bands, missing = bands_from_values(values, categories, metrics, confidence, approximation)
    return BandProfile(
        "reference",
        bands,
        f"computed from the stored runs of {', '.join(categories)}",
        tuple(categories),
        tuple(tids),
        confidence,
        missing,
    )


def band_profile(
    conn: psycopg.Connection,
    name: str,
    tids: Sequence[int],
    categories: Sequence[str] = HUMAN_CATEGORIES,
    confidence: float = 0.95,
    approximation: Approximation = "auto",
    measurement: str = "raw",
) -> BandProfile:
    """A profile by name: `published` (built in) or `reference` (from stored runs, as
    measurement profile `measurement` measures them)."""
    if name == "published":
        if confidence != 0.95:
            raise InvalidInput(
                "the published bands exist at 95 % confidence only", field="confidence"
            )
        return published_profile()
    if name == "reference":
        return reference_profile(
            conn, tids, categories, confidence, approximation, measurement=measurement
        )
    raise InvalidInput(
        f"unknown band profile {name!r}; known: {', '.join(PROFILES)}", field="profile"
    )
