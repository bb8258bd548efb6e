"""`iia db start --replica`, `iia db status`, `iia db stop` on a throwaway local cluster under
/var/tmp (its own state dir and ports, never the shared cluster): the replica is a real
streaming hot standby that replays the primary's writes and refuses its own, it stops with
the cluster, and a second start reuses it."""

from __future__ import annotations

import os
import pwd
import re
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import psycopg
import pytest
from typer.testing import CliRunner

from service.cli.main import app
from service.localdb import LocalCluster
from service.localreplica import LocalReplica

pytestmark = pytest.mark.slow  # starts its own cluster and standby


@pytest.fixture(scope="module")
def state() -> Iterator[Path]:
    root = Path(tempfile.mkdtemp(prefix="iia-localreplica-", dir="/var/tmp"))
    if os.geteuid() == 0:  # the servers run as `postgres`: let it use the state dir
        info = pwd.getpwnam("postgres")
        os.chown(root, info.pw_uid, info.pw_gid)
    try:
        yield root
    finally:
        if (root / "db.env").exists():
            cluster = LocalCluster(root)
            LocalReplica(cluster).stop()
            cluster.stop()
        shutil.rmtree(root, ignore_errors=True)


def _iia(state: Path, *args: str) -> str:
    res = CliRunner().invoke(app, ["db", *args], env={"IIA_STATE_DIR": str(state)})
    assert res.exit_code == 0, res.output
    return res.stdout


def _eventually(url: str, query: str, want: object, timeout_s: float = 30) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        with psycopg.connect(url) as conn:
            try:
                if conn.execute(query).fetchone() == want:
                    return
            except psycopg.errors.UndefinedTable:
                pass  # not replayed yet
        assert time.monotonic() < deadline, f"{query!r} never gave {want!r} on the replica"
        time.sleep(0.1)


def test_start_replica_streams_stops_and_restarts(state: Path) -> None:
    out = _iia(state, "start", "--replica")
    line = re.search(r"^IIA_READ_DATABASE_URLS=(\S+)$", out, re.M)
    assert line, out
    replica_url = line.group(1)
    cluster = LocalCluster(state)
    replica = LocalReplica(cluster)
    assert replica_url == replica.url() and replica.port() != int(cluster._config()["PORT"])
    with psycopg.connect(replica_url) as conn:
        assert conn.execute("SELECT pg_is_in_recovery()").fetchone() == (True,)
    with psycopg.connect(cluster.url(), autocommit=True) as conn:
        assert conn.execute("SELECT pg_is_in_recovery()").fetchone() == (False,)
        conn.execute("CREATE TABLE streamed (v int)")
        conn.execute("INSERT INTO streamed VALUES (41), (1)")
    _eventually(replica_url, "SELECT sum(v) FROM streamed", (42,))
    with psycopg.connect(replica_url) as conn, pytest.raises(psycopg.errors.ReadOnlySqlTransaction):
        conn.execute("INSERT INTO streamed VALUES (0)")

    status = _iia(state, "status").splitlines()
    assert status[0] == "running"
    assert re.fullmatch(rf"replica: running on port {replica.port()}, replay behind: \d+ bytes",
                        status[1]), status  # fmt: skip

    _iia(state, "stop")
    assert not cluster.running() and not replica.running()
    assert _iia(state, "status").splitlines() == [
        "stopped",
        f"replica: stopped (port {replica.port()})",
    ]

    again = _iia(state, "start", "--replica")  # the same standby, started again
    assert f"IIA_READ_DATABASE_URLS={replica.url()}" in again
    with psycopg.connect(cluster.url(), autocommit=True) as conn:
        conn.execute("INSERT INTO streamed VALUES (8)")
    _eventually(replica.url(), "SELECT sum(v) FROM streamed", (50,))
    _iia(state, "stop")
