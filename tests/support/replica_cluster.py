"""A throwaway primary and a streaming hot standby of it (`pg_basebackup -R`), each on its
own loopback port in a temporary directory, for the read-replica tests and bench_scale.

Never the project's or a shared cluster: a fresh `initdb` (scram passwords, loopback only),
stopped and deleted on exit. The servers run as the `postgres` OS user when we are root.
"""

from __future__ import annotations

import os
import pwd
import secrets
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import psycopg
from psycopg.conninfo import make_conninfo

from service.localdb import free_port

BIN = Path("/usr/lib/postgresql/15/bin")


def _owner() -> str | None:
    return "postgres" if os.geteuid() == 0 else None


def _run(args: list[str], env: dict[str, str] | None = None) -> None:
    owner = _owner()
    cmd = ["runuser", "-u", owner, "--", *args] if owner else args
    done = subprocess.run(cmd, capture_output=True, text=True, cwd="/", env=env)
    if done.returncode != 0:
        raise RuntimeError(f"`{' '.join(args)}` failed:\n{(done.stderr or done.stdout)[-2000:]}")


@dataclass
class Server:
    """One server of the pair: its data directory, port and log."""

    pgdata: Path
    port: int
    password: str

    def url(self, dbname: str = "postgres") -> str:
        return make_conninfo(
            host="127.0.0.1", port=self.port, user="postgres", password=self.password,
            dbname=dbname,
        )  # fmt: skip

    def start(self) -> None:
        opts = f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.pgdata}"
        log = str(self.pgdata.parent / f"{self.pgdata.name}.log")
        _run([str(BIN / "pg_ctl"), "-D", str(self.pgdata), "-o", opts, "-l", log, "-w", "start"])

    def stop(self) -> None:
        _run([str(BIN / "pg_ctl"), "-D", str(self.pgdata), "-m", "fast", "-w", "stop"])


@dataclass
class ReplicaPair:
    primary: Server
    replica: Server

    def wait_replayed(self, dbname: str = "postgres", timeout_s: float = 60) -> None:
        """Until the replica has replayed everything the primary has written so far."""
        with psycopg.connect(self.primary.url(dbname), autocommit=True) as p:
            row = p.execute("SELECT pg_current_wal_insert_lsn()").fetchone()
        assert row is not None
        deadline = time.monotonic() + timeout_s
        with psycopg.connect(self.replica.url(dbname), autocommit=True) as r:
            while True:
                done = r.execute(
                    "SELECT pg_last_wal_replay_lsn() >= %s::pg_lsn", (row[0],)
                ).fetchone()
                if done and done[0]:
                    return
                if time.monotonic() > deadline:
                    raise RuntimeError("the replica did not catch up")
                time.sleep(0.05)


@contextmanager
def replica_pair() -> Iterator[ReplicaPair]:
    """Start a primary (wal_level replica, wal senders, a replication entry in pg_hba) and a
    streaming hot standby made by `pg_basebackup -R`; both stopped and deleted on exit."""
    root = Path(tempfile.mkdtemp(prefix="iia-replicas-", dir="/var/tmp"))
    owner = _owner()
    if owner:
        info = pwd.getpwnam(owner)
        os.chown(root, info.pw_uid, info.pw_gid)
    password = secrets.token_urlsafe(18)
    pwfile = root / "pw"
    pwfile.write_text(password + "\n")
    if owner:
        os.chown(pwfile, info.pw_uid, info.pw_gid)
    primary = Server(root / "primary", free_port(), password)
    replica = Server(root / "replica", free_port(), password)
    started: list[Server] = []
    try:
        _run([str(BIN / "initdb"), "-D", str(primary.pgdata), "-U", "postgres",
              "--auth=scram-sha-256", f"--pwfile={pwfile}", "-E", "UTF8", "--locale=C.UTF-8"])  # fmt: skip
        with (primary.pgdata / "postgresql.conf").open("a") as conf:
            conf.write("wal_level = replica\nmax_wal_senders = 5\nhot_standby = on\n"
                       "fsync = off\nsynchronous_commit = on\nshared_buffers = 64MB\n")  # fmt: skip
        primary.start()
        started.append(primary)
        env = dict(os.environ, PGPASSWORD=password)
        _run([str(BIN / "pg_basebackup"), "-h", "127.0.0.1", "-p", str(primary.port),
              "-U", "postgres", "-D", str(replica.pgdata), "-R", "-X", "stream",
              "--checkpoint=fast"], env=env)  # fmt: skip
        replica.start()
        started.append(replica)
        yield ReplicaPair(primary, replica)
    finally:
        for server in reversed(started):
            try:
                server.stop()
            except RuntimeError:
                pass  # stopped by the test already
        shutil.rmtree(root, ignore_errors=True)
