"""Units and metric defaults that every layer needs, importable without any dependency (the
CLI reads them when it starts, before it imports psycopg or numpy)."""

#: Metres per UT2004 unit ("unreal unit"): the dissertation's maps are in these units.
UT2004_UNIT_M = 0.01905

#: The metrics' thresholds (docs/metrics.md §3): v_min in metres per second (the
#: dissertation's 1 uu/s, converted per run by its terrain's unit_m), jitters in degrees.
V_MIN = UT2004_UNIT_M
CCD_JITTER_DEG = 0.0
HRL_JITTER_DEG = 0.005
