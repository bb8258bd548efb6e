"""A streaming hot standby of the project-owned local cluster (`iia db start --replica`).

Made once with `pg_basebackup -R` from the running local cluster into `replica/` beside its
data directory; it runs on its own loopback port (kept in `replica.env` in the state dir),
replays the primary's WAL as it streams, and answers read-only queries: the URL to list in
IIA_READ_DATABASE_URLS. PostgreSQL 15's defaults already allow it (wal_level replica, WAL
senders, initdb's `host replication` line for 127.0.0.1 with scram passwords).
"""

from __future__ import annotations

import os
import shutil
import time

from service.localdb import DBNAME, PG_BIN, USER, ClusterError, LocalCluster, free_port, port_in_use


class LocalReplica:
    """The standby of `cluster`: `replica/` and `replica.log` beside its pgdata."""

    def __init__(self, cluster: LocalCluster) -> None:
        self.cluster = cluster
        self.pgdata = cluster.pgdata.parent / "replica"
        self.log_file = cluster.pgdata.parent / "replica.log"
        self.env_file = cluster.state_dir / "replica.env"

    def exists(self) -> bool:
        return (self.pgdata / "standby.signal").exists() and self.env_file.exists()

    def port(self) -> int:
        for line in self.env_file.read_text().splitlines():
            if line.startswith("PORT="):
                return int(line.split("=", 1)[1])
        raise ClusterError(f"{self.env_file} has no PORT: remove {self.pgdata} and start again")

    def url(self, dbname: str = DBNAME) -> str:
        """The replica's URL: the primary's user and password, the replica's port."""
        password = self.cluster._config()["PASSWORD"]
        return f"postgresql://{USER}:{password}@127.0.0.1:{self.port()}/{dbname}"

    def running(self) -> bool:
        if not self.pgdata.exists():
            return False
        status = [str(PG_BIN / "pg_ctl"), "-D", str(self.pgdata), "status"]
        return self.cluster._run(status, check=False).returncode == 0

    def _set_port(self, port: int) -> None:
        """The replica's own port: its postgresql.auto.conf came from the primary's."""
        conf = self.pgdata / "postgresql.auto.conf"
        lines = [ln for ln in conf.read_text().splitlines() if not ln.startswith("port =")]
        conf.write_text("\n".join([*lines, f"port = {port}"]) + "\n")
        self.env_file.write_text(f"PORT={port}\nPGDATA={self.pgdata}\n")
        self.env_file.chmod(0o600)

    def create(self) -> None:
        """Copy the running primary with `pg_basebackup -R` (standby.signal, primary_conninfo)."""
        cfg = self.cluster._config()
        if self.pgdata.exists():
            shutil.rmtree(self.pgdata)  # a half-made copy from an interrupted start
        self.pgdata.mkdir(mode=0o700)
        self.cluster._chown(self.pgdata)
        env = dict(os.environ, PGPASSWORD=cfg["PASSWORD"])
        self.cluster._run(
            [str(PG_BIN / "pg_basebackup"), "-h", "127.0.0.1", "-p", cfg["PORT"], "-U", USER,
             "-D", str(self.pgdata), "-R", "-X", "stream", "--checkpoint=fast"],
            env=env,
        )  # fmt: skip
        self._set_port(free_port())

    def start(self) -> str:
        """Make the standby once, start it if stopped, wait until it answers; its URL. The
        primary must run (`LocalCluster.start`)."""
        if not self.cluster.running():
            raise ClusterError("the local cluster is not running: run `iia db start` first")
        if not self.exists():
            self.create()
        if not self.running():
            if port_in_use(self.port()):
                self._set_port(free_port())
            if not self.log_file.exists():
                self.log_file.touch()
            self.cluster._chown(self.log_file)
            self.cluster._run(
                [str(PG_BIN / "pg_ctl"), "-D", str(self.pgdata), "-l", str(self.log_file),
                 "-w", "-t", "60", "start"]
            )  # fmt: skip
        self._wait_ready()
        return self.url()

    def _wait_ready(self, timeout_s: float = 60.0) -> None:
        """Until the standby accepts connections and is in recovery (a hot standby)."""
        import psycopg

        deadline = time.monotonic() + timeout_s
        while True:
            try:
                with psycopg.connect(self.url(), connect_timeout=3) as conn:
                    row = conn.execute("SELECT pg_is_in_recovery()").fetchone()
                if row != (True,):
                    raise ClusterError(f"{self.pgdata} is not a standby (promoted?)")
                return
            except psycopg.OperationalError:
                if time.monotonic() > deadline:
                    raise ClusterError(
                        f"the replica did not come up; see {self.log_file}"
                    ) from None
                time.sleep(0.2)

    def lag_bytes(self) -> int | None:
        """How far the replica's replay is behind the primary's WAL, in bytes (None: unknown)."""
        import psycopg

        try:
            with psycopg.connect(self.cluster.url(), connect_timeout=3) as p:
                row = p.execute("SELECT pg_current_wal_lsn()::text").fetchone()
            with psycopg.connect(self.url(), connect_timeout=3) as r:
                lag = r.execute(
                    "SELECT pg_wal_lsn_diff(%s::pg_lsn, pg_last_wal_replay_lsn())::bigint",
                    (row[0] if row else None,),
                ).fetchone()
        except psycopg.Error:
            return None
        return max(0, int(lag[0])) if lag and lag[0] is not None else None

    def stop(self) -> bool:
        """Stop the standby if it runs (its data is kept); True when it was running."""
        if not self.running():
            return False
        self.cluster._run(
            [str(PG_BIN / "pg_ctl"), "-D", str(self.pgdata), "-m", "fast", "-w", "stop"]
        )
        return True
