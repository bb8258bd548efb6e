"""Scale benchmark: IIA* routes/s over HTTP with 1, 2 and 4 service workers and with 0 and 1
read replicas, with the CPU each process used (service, primary, replica, the load client).

Runs on a throwaway primary and its `pg_basebackup -R` hot standby (tests/support/replica_cluster.py:
own ports under /var/tmp, never a shared cluster) with the Altona OSM terrain; every
configuration plans the same routes (same pairs, same seeds) with the same number of
concurrent clients, in interleaved rounds, so each ratio is against the 1-worker/0-replica
baseline of the same run. Writes its section of BENCHMARKS.md.
Usage: .venv/bin/python bench/bench_scale.py
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import sys
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import psycopg
from psycopg import sql

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.benchlib import machine, write_section  # noqa: E402
from loaders.osm import load_osm  # noqa: E402
from service.migrate import migrate  # noqa: E402
from tests.support.replica_cluster import ReplicaPair, Server, replica_pair  # noqa: E402
from tests.support.service import spawn_service, stop_service  # noqa: E402

ALTONA = ROOT / "data" / "osm" / "altona-walkable.overpass.json"
DB = "iia_scale"
MARK = "scale"
WORKERS = (1, 2, 4)
REPLICAS = (0, 1)
CLIENTS = 8  # concurrent HTTP clients in every configuration
REQUESTS = 64  # routes per configuration and round
MAX_S = 60.0  # no new request after this long in one configuration
ROUNDS = 2
PAIRS = 8  # start/destination pairs ~250 m apart; seeds vary per request
TICK = os.sysconf("SC_CLK_TCK")


# -- CPU of process trees from /proc ---------------------------------------------------------
def _stat(pid: int) -> list[str] | None:
    """Fields of /proc/<pid>/stat after the command name (field 3 onwards), or None."""
    try:
        raw = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return raw[raw.rindex(")") + 2 :].split()


def _tree(root: int) -> list[int]:
    """`root` and its live descendants."""
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (f := _stat(int(entry.name))):
            parents.setdefault(int(f[1]), []).append(int(entry.name))
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo.extend(parents.get(pid, []))
    return out


def tree_cpu_s(root: int) -> float:
    """CPU seconds (user + system) a process tree used so far: every live member's own time
    plus what its reaped children used (utime, stime, cutime, cstime), so a backend or worker
    that exits between two readings still counts."""
    ticks = 0
    for pid in _tree(root):
        if f := _stat(pid):
            ticks += sum(int(x) for x in f[11:15])
    return ticks / TICK


def own_cpu_s() -> float:
    """CPU seconds of this process alone (the load client's threads), not of its children."""
    f = _stat(os.getpid())
    assert f is not None
    return (int(f[11]) + int(f[12])) / TICK


def machine_busy_s() -> float:
    """CPU seconds all cores spent outside idle and iowait since boot (/proc/stat)."""
    cpu = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    return (sum(cpu) - cpu[3] - cpu[4]) / TICK


def postmaster(server: Server) -> int:
    return int((server.pgdata / "postmaster.pid").read_text().split()[0])


# -- the load ---------------------------------------------------------------------------------
@dataclass
class Result:
    workers: int
    replicas: int
    round: int
    routes: int
    errors: int
    wall_s: float
    cpu_s: dict[str, float]  # service, primary, replica, client, machine
    servers: dict[str, int]  # X-Read-Server of the answers

    @property
    def rps(self) -> float:
        return self.routes / self.wall_s


def route_bodies(url: str) -> list[dict[str, Any]]:
    """REQUESTS route requests over PAIRS Altona pairs ~250 m apart, seeds 0..REQUESTS-1."""
    with psycopg.connect(url) as conn:
        rows = conn.execute(
            "SELECT a.ext_id, (SELECT b.ext_id FROM iia.navpoint b"
            "  WHERE b.terrain_id = a.terrain_id"
            "  ORDER BY abs(ST_Distance(a.geom, b.geom) - 250), b.id LIMIT 1)"
            " FROM iia.navpoint a JOIN iia.terrain t ON t.id = a.terrain_id"
            " WHERE t.name = 'altona' ORDER BY a.id"
        ).fetchall()
    step = len(rows) // PAIRS
    pairs = [rows[i * step] for i in range(PAIRS)]
    return [
        {"start": pairs[s % PAIRS][0], "destination": pairs[s % PAIRS][1], "seed": s}
        for s in range(REQUESTS)
    ]


def load(base: str, bodies: list[dict[str, Any]]) -> tuple[int, int, float, Counter[str]]:
    """POST the bodies with CLIENTS concurrent clients, none started after MAX_S: routes
    answered 201, other answers, wall time, and which server the reads went to."""
    errors, routes, servers = 0, 0, Counter[str]()
    lock = threading.Lock()
    t0 = time.perf_counter()

    local = threading.local()
    clients: list[httpx.Client] = []

    def one(body: dict[str, Any]) -> None:
        nonlocal errors, routes
        if time.perf_counter() - t0 > MAX_S:
            return
        if not hasattr(local, "client"):  # one client per thread: its connection never idles
            local.client = httpx.Client(base_url=base, timeout=120)
            with lock:
                clients.append(local.client)
        try:
            res = local.client.post("/terrains/altona/routes", json=body)
        except httpx.TransportError:
            with lock:
                errors += 1  # counted, not retried: a POST stores a run
            return
        with lock:
            servers[res.headers.get("X-Read-Server", "?")] += 1
            if res.status_code == 201:
                routes += 1
            else:
                errors += 1

    try:
        with ThreadPoolExecutor(CLIENTS) as pool:
            list(pool.map(one, bodies))
    finally:
        for c in clients:
            c.close()
    return routes, errors, time.perf_counter() - t0, servers


def measure(
    pair: ReplicaPair, bodies: list[dict[str, Any]], workers: int, replicas: int, rnd: int
) -> Result:
    env: dict[str, Any] = {"IIA_POOL_MAX_SIZE": "8"}  # Any: spawn_service also takes floats
    if replicas:
        env["IIA_READ_DATABASE_URLS"] = pair.replica.url(DB)
    proc, base = spawn_service(pair.primary.url(DB), ready="/ready", workers=workers, **env)
    try:
        load(base, bodies[: CLIENTS * 2])  # warm up every worker's pool and caches
        roots = {
            "service": proc.pid,
            "primary": postmaster(pair.primary),
            "replica": postmaster(pair.replica),
        }

        def reading() -> dict[str, float]:
            cpu = {k: tree_cpu_s(p) for k, p in roots.items()}
            return cpu | {"client": own_cpu_s(), "machine": machine_busy_s()}

        before = reading()
        routes, errors, wall, servers = load(base, bodies)
        after = reading()
    finally:
        stop_service(proc)
    cpu = {k: after[k] - before[k] for k in before}
    return Result(workers, replicas, rnd, routes, errors, wall, cpu, dict(servers))


def main() -> None:
    # A terminated benchmark still stops its service and servers (the `finally` blocks).
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    results: list[Result] = []
    with replica_pair() as pair:
        with psycopg.connect(pair.primary.url(), autocommit=True) as conn:
            conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(DB)))
        migrate(pair.primary.url(DB))
        with psycopg.connect(pair.primary.url(DB)) as conn:
            load_osm(conn, "altona", ALTONA)
        with psycopg.connect(pair.primary.url(DB), autocommit=True) as conn:
            conn.execute("ANALYZE")  # plans as on a settled database, not on empty statistics
        pair.wait_replayed(DB)
        bodies = route_bodies(pair.primary.url(DB))
        for rnd in range(ROUNDS):  # interleaved, so drift in the machine's load hits all
            for replicas in REPLICAS:
                for workers in WORKERS:
                    r = measure(pair, bodies, workers, replicas, rnd)
                    print(f"round {rnd} workers {workers} replicas {replicas}: "
                          f"{r.rps:.2f} routes/s, cpu {r.cpu_s}", flush=True)  # fmt: skip
                    results.append(r)
    out = ROOT / "bench" / "out"  # raw numbers, git-ignored
    out.mkdir(exist_ok=True)
    (out / "scale.json").write_text(json.dumps([r.__dict__ for r in results], indent=1))
    write(results)


def _mean(rs: list[Result], key: str) -> float:
    return statistics.mean(r.cpu_s[key] / r.wall_s for r in rs)


def write(results: list[Result]) -> None:
    def group(w: int, n: int) -> list[Result]:
        return [r for r in results if r.workers == w and r.replicas == n]

    base_rps = statistics.mean(r.rps for r in group(1, 0))
    lines = [
        "## Scale: workers and read replicas (bench/bench_scale.py)",
        "",
        f"{machine()}; PostgreSQL 15, pgRouting 3.4. A throwaway primary and its "
        "`pg_basebackup -R` hot standby (fsync off, shared_buffers 64 MB) on the same machine; "
        f"a real `iia serve --workers N` (pool 8 per worker) on 127.0.0.1; {CLIENTS} concurrent "
        f"httpx clients in this process; IIA* with the default parameters on the Altona OSM "
        f"terrain, {REQUESTS} routes per configuration and round ({PAIRS} pairs ~250 m apart, "
        f"seeds 0..{REQUESTS - 1}: the same routes everywhere), {ROUNDS} interleaved rounds "
        "(means shown), after a warm-up of each service. CPU is user + system time of each "
        "process tree from /proc (the service's supervisor and workers; each postmaster and "
        "its backends; the load client) divided by wall time, in cores: **2.00 is the whole "
        "machine**. `machine` is every process on the machine, including other engineers' "
        "work sharing the 2 cores during the run.",
        "",
        "| workers | replicas | routes/s | ratio | errors | service | primary | replica "
        "| client | machine | reads served by |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n in REPLICAS:
        for w in WORKERS:
            rs = group(w, n)
            rps = statistics.mean(r.rps for r in rs)
            served: Counter[str] = Counter()
            for r in rs:
                served.update(r.servers)
            lines.append(
                f"| {w} | {n} | {rps:.2f} | **{rps / base_rps:.2f}×** "
                f"| {sum(r.errors for r in rs)} | {_mean(rs, 'service'):.2f} "
                f"| {_mean(rs, 'primary'):.2f} | {_mean(rs, 'replica'):.2f} "
                f"| {_mean(rs, 'client'):.2f} | {_mean(rs, 'machine'):.2f} "
                f"| {', '.join(f'{k} {v}' for k, v in sorted(served.items()))} |"
            )
    per_route = {
        k: statistics.mean(r.cpu_s[k] / r.routes for r in group(1, 0)) * 1000
        for k in ("service", "primary", "client")
    }
    lines += [
        "",
        "CPU per route at the baseline (1 worker, 0 replicas): "
        f"service {per_route['service']:.0f} ms, primary {per_route['primary']:.0f} ms, "
        f"client {per_route['client']:.0f} ms. Ratios are against the baseline of the same run "
        f"({base_rps:.2f} routes/s). docs/scaling.md reads these numbers.",
    ]
    write_section(MARK, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
