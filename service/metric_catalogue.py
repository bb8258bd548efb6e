"""The metric catalogue: every per-run quantity the service measures, declared once.

Python reads the tuples below; SQL reads the same catalogue through the objects that
`service.metric_sql` generates from it at `iia migrate` (the stored table's columns, the
view `iia_api.run_metrics`, the long form's `(metric, value)` pairs, the table
`iia_api.metric` and the thresholds' defaults). Adding a metric means: an entry here, its
formula in `sql/30_metrics.sql` and `service/measure/metrics.py` (tests keep the two equal),
its test and its docs (docs/metrics.md).

Standard library only: the CLI reads the defaults when it starts, before it imports psycopg
or numpy (tests/test_cli_startup.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from service.units import UT2004_UNIT_M

#: The metrics' thresholds (docs/metrics.md §3): v_min in metres per second (the
#: dissertation's 1 uu/s, converted per run by its terrain's unit_m), jitters in degrees.
V_MIN = UT2004_UNIT_M
CCD_JITTER_DEG = 0.0
HRL_JITTER_DEG = 0.005
#: The same by the name of the SQL parameter default (`iia_api.threshold_default(name)`).
THRESHOLDS: dict[str, float] = {
    "v_min": V_MIN,
    "ccd_jitter_deg": CCD_JITTER_DEG,
    "hrl_jitter_deg": HRL_JITTER_DEG,
}

SqlType = Literal["double precision", "bigint", "text"]
Method = Literal["wilcoxon", "t", "exponential"]


@dataclass(frozen=True)
class Metric:
    """One per-run quantity. `report` is its place in the statistics (None: not a statistic,
    e.g. a count that only qualifies another metric); `stored` is False for a feature
    derived in Python from stored columns."""

    name: str
    sql_type: SqlType
    unit: str
    label: str
    title: str
    report: int | None = None
    #: the confidence interval of the statistics (docs/statistics.md)
    interval: Method = "t"
    #: gets an interval in the reports and `iia stats` by default
    reported: bool = False
    #: has a human band (docs/statistics.md); MCDD failed validation but is still banded
    banded: bool = False
    #: one of the dissertation's validated metrics, which make the combined verdict
    validated: bool = False
    #: compared by the realism statistics and the calibration objective (docs/realism.md)
    realism_feature: bool = False
    stored: bool = True

    def as_row(self) -> dict[str, object]:
        """The metric as a row of the view `iia_api.metric` and of GET /metrics, by column."""
        return {
            "name": self.name,
            "sql_type": self.sql_type,
            "unit": self.unit,
            "label": self.label,
            "title": self.title,
            "report_order": self.report,
            "interval_method": self.interval,
            "reported": self.reported,
            "banded": self.banded,
            "validated": self.validated,
            "realism_feature": self.realism_feature,
            "stored": self.stored,
        }


CATALOGUE: tuple[Metric, ...] = (
    Metric("n_observations", "bigint", "samples", "N", "samples", report=17),
    Metric("n_moving", "bigint", "samples", "N moving", "moving samples"),
    Metric("elapsed_ms", "bigint", "ms", "elapsed", "elapsed time (ms)", report=14),
    Metric("moving_ms", "bigint", "ms", "moving", "moving time (ms)", report=15),
    Metric("idle_ms", "bigint", "ms", "idle", "idle time (ms)", report=16),
    Metric("path_length", "double precision", "terrain units", "path", "path length", report=12),
    Metric(
        "straight_line_distance",
        "double precision",
        "terrain units",
        "SL",
        "straight-line distance",
        report=13,
    ),
    Metric("h_sl_deg", "double precision", "degrees", "H_SL", "straight-line heading"),
    Metric("sl_from", "text", "", "SL from", "where SL's end points come from"),
    Metric(
        "cd",
        "double precision",
        "1",
        "CD",
        "CD (path length / straight-line distance)",
        report=1,
        interval="wilcoxon",
        reported=True,
        banded=True,
        validated=True,
        realism_feature=True,
    ),
    Metric(
        "efficiency",
        "double precision",
        "1",
        "SL / path",
        "efficiency (straight-line distance / path length)",
        report=18,
    ),
    Metric(
        "ccd",
        "double precision",
        "radians",
        "CCD",
        "CCD (radians)",
        report=2,
        reported=True,
        banded=True,
        validated=True,
    ),
    Metric(
        "ccd_per_sl",
        "double precision",
        "radians per metre",
        "CCD/SL",
        "CCD / SL (radians turned per metre of straight line)",
        realism_feature=True,
        stored=False,
    ),
    Metric(
        "mcdd",
        "double precision",
        "radians",
        "MCDD",
        "MCDD (radians per unit of normalized distance)",
        report=3,
        interval="exponential",
        reported=True,
        banded=True,
    ),
    Metric("nrd_n", "bigint", "samples", "NRD N", "headings of NRD"),
    Metric("nrd_mean", "double precision", "degrees", "NRD mean", "NRD mean (degrees)", report=5),
    Metric(
        "nrd_r",
        "double precision",
        "1",
        "NRD R",
        "NRD mean resultant length R",
        report=4,
        reported=True,
        banded=True,
        validated=True,
        realism_feature=True,
    ),
    Metric(
        "nrd_circular_variance",
        "double precision",
        "1",
        "NRD V",
        "NRD circular variance",
        report=6,
    ),
    Metric(
        "nrd_angular_deviation",
        "double precision",
        "radians",
        "NRD s",
        "NRD angular deviation (radians)",
        report=7,
    ),
    Metric("nrd_skew", "double precision", "1", "NRD b", "NRD skew b", report=8, reported=True),
    Metric(
        "nrd_kurtosis",
        "double precision",
        "1",
        "NRD k",
        "NRD kurtosis k",
        report=9,
        reported=True,
    ),
    Metric(
        "hrl",
        "double precision",
        "percent",
        "HRL",
        "HRL (100 × mean normalized heading run length)",
        report=10,
        reported=True,
        banded=True,
        validated=True,
        realism_feature=True,
    ),
    Metric("fcd", "double precision", "ms", "FCD", "FCD (ms)", report=11, reported=True),
    Metric("heading_runs", "bigint", "runs", "runs", "heading runs"),
)

BY_NAME: dict[str, Metric] = {m.name: m for m in CATALOGUE}
#: The stored columns of a metric row, in column order (after the run's identity columns).
COLUMNS: tuple[str, ...] = tuple(m.name for m in CATALOGUE if m.stored)
#: The statistics (`iia_api.run_metric_value`, `iia stats -m`), in report order.
STATISTICS: tuple[str, ...] = tuple(
    m.name for m in sorted((m for m in CATALOGUE if m.report), key=lambda m: m.report or 0)
)
#: The metrics that get an interval in the reports, in report order.
REPORTED: tuple[str, ...] = tuple(m for m in STATISTICS if BY_NAME[m].reported)
#: Metrics with a human band.
BANDED: tuple[str, ...] = tuple(m for m in STATISTICS if BY_NAME[m].banded)
#: The metrics of the combined verdict (the dissertation's validated metrics).
VALIDATED: tuple[str, ...] = tuple(m for m in STATISTICS if BY_NAME[m].validated)
#: The metrics of the realism comparison and the calibration objective.
REALISM_FEATURES: tuple[str, ...] = tuple(m.name for m in CATALOGUE if m.realism_feature)


def label(name: str) -> str:
    """The short label of a metric (a table's column head), or the name itself."""
    m = BY_NAME.get(name)
    return m.label if m else name


def title(name: str) -> str:
    """The label with its unit (a figure's axis), or the name itself."""
    m = BY_NAME.get(name)
    return m.title if m else name


def interval_method(name: str) -> Method:
    """The confidence interval docs/statistics.md gives a metric (t unless declared)."""
    m = BY_NAME.get(name)
    return m.interval if m else "t"
