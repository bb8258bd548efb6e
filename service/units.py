"""Units that every layer needs, importable without any dependency (the CLI reads them when
it starts, before it imports psycopg or numpy). The metrics' thresholds are in
`service.metric_catalogue`."""

#: Metres per UT2004 unit ("unreal unit"): the dissertation's maps are in these units.
UT2004_UNIT_M = 0.01905
