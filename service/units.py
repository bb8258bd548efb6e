"""Units that every layer needs, importable without any dependency (the CLI reads them when
it starts, before it imports psycopg or numpy). The metrics' thresholds are in
`service.metric_catalogue`."""

import math

#: Metres per UT2004 unit ("unreal unit"): the dissertation's maps are in these units.
UT2004_UNIT_M = 0.01905


def is_ut2004_unit(unit_m: float) -> bool:
    """Whether a terrain's unit is the UT2004 unit: how the project recognises a UT2004 map
    (its default walker is the `ut2004` bot, `iia reproduce ut2004` accepts it)."""
    return math.isclose(unit_m, UT2004_UNIT_M, rel_tol=1e-9)
