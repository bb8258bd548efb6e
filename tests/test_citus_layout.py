"""The schema keeps the Citus layout of docs/scaling.md open: every table that would be
distributed by run id leads its primary key and unique indexes with it, and references only
co-located or reference tables (checked in the catalogue of a migrated database)."""

from __future__ import annotations

import psycopg

#: table -> its distribution column (docs/scaling.md)
DISTRIBUTED = {
    "run": "id",
    "run_segment": "run_id",
    "observation": "run_id",
    "run_metric_store": "run_id",
}
#: unique indexes Citus could not enforce on a distributed table, and why they stay for now
KNOWN_EXCEPTIONS = {"run_content_uq"}  # duplicate-trace guard: docs/scaling.md, "changes"

_UNIQUE = """
SELECT i.relname, a.attname
FROM pg_index x
JOIN pg_class t ON t.oid = x.indrelid
JOIN pg_namespace n ON n.oid = t.relnamespace
JOIN pg_class i ON i.oid = x.indexrelid
JOIN pg_attribute a ON a.attrelid = t.oid AND a.attnum = x.indkey[0]
WHERE n.nspname = 'iia' AND t.relname = %s AND x.indisunique
"""

_FKEYS = """
SELECT c.conname, f.relname
FROM pg_constraint c
JOIN pg_class t ON t.oid = c.conrelid
JOIN pg_class f ON f.oid = c.confrelid
JOIN pg_namespace n ON n.oid = t.relnamespace
WHERE n.nspname = 'iia' AND c.contype = 'f' AND t.relname = %s
"""


def test_distribution_column_leads_unique_keys(conn: psycopg.Connection) -> None:
    for table, column in DISTRIBUTED.items():
        rows = conn.execute(_UNIQUE, (table,)).fetchall()
        assert rows, table
        bad = {name for name, first in rows if first != column} - KNOWN_EXCEPTIONS
        assert bad == set(), (table, bad)


def test_observation_is_hash_partitioned_by_run(conn: psycopg.Connection) -> None:
    row = conn.execute(
        "SELECT pg_get_partkeydef('iia.observation'::regclass),"
        " (SELECT count(*) FROM pg_inherits WHERE inhparent = 'iia.observation'::regclass)"
    ).fetchone()
    assert row == ("HASH (run_id)", 16)  # 16 partitions: 16 (or a multiple) Citus shards


def test_foreign_keys_stay_colocated_or_hit_reference_tables(conn: psycopg.Connection) -> None:
    """A distributed table may reference a co-located distributed table (by run id) or a
    reference table (terrain data); never another distributed table by another column."""
    for table in DISTRIBUTED:
        for name, target in conn.execute(_FKEYS, (table,)).fetchall():
            assert target == "run" or target not in DISTRIBUTED, (table, name, target)
