"""Files and manifests of observation logs → `load_rows`, with the format chosen by extension.

One rule for empty inputs: a file that holds no samples (an empty file, a CSV with only its
header, NDJSON without objects, a GPX without track points) is rejected, like an empty
HTTP upload. When the database goes away during a load, the report says exactly which runs
were committed: the runs of batches never committed are `rejected`, and those whose COMMIT
was cut off are looked up on a new connection (`unknown` if that fails too).
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import psycopg
from psycopg.conninfo import make_conninfo

from loaders.gpx import gpx_rows
from loaders.observation_batches import load_rows
from loaders.observation_formats import csv_rows, ndjson_rows
from loaders.observations import LoadResult, Row, RunMeta
from service.errors import DomainError, LoadError
from service.terrains import Terrain, find_terrain

FORMATS = {".csv": "csv", ".txt": "csv", ".ndjson": "ndjson", ".jsonl": "ndjson", ".gpx": "gpx"}


def terrain(conn: psycopg.Connection, name: str) -> Terrain:
    """The terrain to load into; the look-up's read transaction is ended, so that the
    load's batches each start their own."""
    try:
        return find_terrain(conn, name)
    finally:
        conn.rollback()


def file_format(path: Path) -> str:
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise LoadError(str(path), f"unknown format {path.suffix!r}; use .csv, .ndjson or .gpx")
    return fmt


def rows_of(
    stream: IO[bytes],
    name: str,
    fmt: str,
    t: Terrain,
    *,
    run_column: str = "run",
    on_bytes: Callable[[int], None] | None = None,
) -> Iterator[Row]:
    """The rows of one log in format `fmt` (csv, ndjson, gpx)."""
    if fmt == "csv":
        return csv_rows(stream, name, run_column=run_column, on_bytes=on_bytes)
    if fmt == "ndjson":
        return ndjson_rows(stream, name, run_column=run_column, on_bytes=on_bytes)
    if fmt == "gpx":
        return gpx_rows(stream, name, srid=t.srid, unit_m=t.unit_m)
    raise LoadError(name, f"unknown format {fmt!r}")


@dataclass(frozen=True)
class Job:
    """One file to load, with its run metadata and (single-run files) run key."""

    path: Path
    meta: RunMeta
    key: str | None = None


def read_manifest(path: Path, defaults: RunMeta) -> list[Job]:
    """Jobs from a manifest CSV: file, category, subject, config, run (paths relative to it)."""
    name = str(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            reader = csv.DictReader(f)
            fields = [c.strip().lower() for c in reader.fieldnames or []]
            if "file" not in fields:
                raise LoadError(name, "a manifest needs a 'file' column", line=1, field="file")
            jobs = []
            for lineno, rec in enumerate(reader, start=2):
                rec = {k.strip().lower(): (v or "").strip() for k, v in rec.items() if k}
                if not rec.get("file"):
                    raise LoadError(name, "a value is required", line=lineno, field="file")
                category = rec.get("category") or defaults.category
                if not category:
                    raise LoadError(name, "a category is required", line=lineno, field="category")
                meta = RunMeta(
                    category,
                    rec.get("subject") or defaults.subject,
                    rec.get("config") or defaults.config,
                    rec.get("source") or defaults.source,
                )
                jobs.append(Job(path.parent / rec["file"], meta, rec.get("run") or None))
    except OSError as exc:
        raise LoadError(name, f"cannot read: {exc.strerror}") from exc
    return jobs


def load_jobs(
    conn: psycopg.Connection,
    t: Terrain,
    jobs: list[Job],
    *,
    run_column: str = "run",
    on_bytes: Callable[[int], None] | None = None,
    workers: int = 1,
) -> LoadResult:
    """Load every job; a file that cannot be read or parsed is one rejected entry.

    `workers` > 1: a big multi-run CSV log is loaded by that many processes at once
    (`loaders.observation_parallel`); other files load serially.
    """
    from loaders.observation_checks import annotate
    from loaders.observations import RunOutcome

    result = LoadResult()
    for job in jobs:
        name = str(job.path)
        before = len(result.runs)
        try:
            fmt = file_format(job.path)
            if workers > 1 and fmt == "csv" and _parallel(job.path, run_column):
                from loaders.observation_parallel import load_shared

                shared = load_shared(
                    conn, t, job, workers=workers, run_column=run_column, on_bytes=on_bytes
                )
                result.runs.extend(shared.runs)
                continue
            with job.path.open("rb") as f:
                rows = rows_of(f, name, fmt, t, run_column=run_column, on_bytes=on_bytes)
                load_rows(
                    conn,
                    t.id,
                    t.srid,
                    name,
                    rows,
                    job.meta,
                    ext_key=job.key or job.path.stem,
                    result=result,
                )
        except LoadError as exc:
            conn.rollback()
            result.runs.append(
                RunOutcome(file=name, key=job.key, status="rejected", error=exc.message)
            )
        except (psycopg.OperationalError, DomainError) as exc:
            if isinstance(exc, DomainError) and exc.status != 503:
                raise
            _confirm(conn, result.runs[before:])
            stored = sum(1 for r in result.runs[before:] if r.status == "loaded")
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            result.runs.append(RunOutcome(
                file=name, key=job.key, status="rejected",
                error=f"{name}: the load was interrupted ({reason}); {stored} run(s) of the file"
                " are stored, load it again to store the rest",
            ))  # fmt: skip
            return result  # the database is gone: the remaining files are not tried
        except OSError as exc:
            result.runs.append(
                RunOutcome(
                    file=name,
                    key=job.key,
                    status="rejected",
                    error=f"{name}: cannot read: {exc.strerror}",
                )
            )
        if len(result.runs) == before:
            result.runs.append(RunOutcome(
                file=name, key=job.key, status="rejected",
                error=f"{name}: no observations: the file holds no samples",
            ))  # fmt: skip
    annotate(conn, result.runs)
    return result


def _confirm(conn: psycopg.Connection, runs: list[Any]) -> None:
    """Look up, on a new connection, the runs whose COMMIT was cut off (status unknown)."""
    unsure = [r for r in runs if r.status == "unknown" and r.run_id is not None]
    if not unsure:
        return
    try:
        url = make_conninfo(conn.info.dsn, password=conn.info.password or None)
        with psycopg.connect(url, connect_timeout=5) as probe:
            found = {
                int(r[0])
                for r in probe.execute(
                    "SELECT id FROM iia.run WHERE id = ANY(%s)", ([r.run_id for r in unsure],)
                )
            }
    except psycopg.Error:
        for r in unsure:
            r.error = (
                f"{r.file}: the connection was lost while run {r.run_id} was committed; whether"
                " it is stored is unknown: load the file again (a stored run is then reported"
                " as already stored)"
            )
        return
    for r in unsure:
        if r.run_id in found:
            r.status = "loaded"
        else:
            r.status, r.run_id, r.observations = "rejected", None, 0
            r.error = f"{r.file}: not stored: the load was interrupted at its commit"


def _parallel(path: Path, run_column: str) -> bool:
    from loaders.observation_parallel import PARALLEL_BYTES, has_run_column

    return path.stat().st_size >= PARALLEL_BYTES and has_run_column(str(path), run_column)
