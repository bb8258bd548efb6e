"""A project-owned PostgreSQL 15 cluster with PostGIS and pgRouting, for machines without Docker.

The cluster lives in the state directory (IIA_STATE_DIR, by default `~/.local/share/iia`;
service/resources.py), listens on 127.0.0.1 only (no Unix socket), on a free port chosen
at first start, with a generated password. As root it is run as the `postgres` OS user,
since `initdb` refuses to run as root.
"""

from __future__ import annotations

import os
import pwd
import secrets
import shutil
import socket
import subprocess
import time
from pathlib import Path

PG_VERSION = "15"
PG_BIN = Path(f"/usr/lib/postgresql/{PG_VERSION}/bin")
EXTENSION_DIR = Path(f"/usr/share/postgresql/{PG_VERSION}/extension")
PACKAGES = {
    "initdb": f"postgresql-{PG_VERSION}",
    "postgis": f"postgresql-{PG_VERSION}-postgis-3",
    "pgrouting": f"postgresql-{PG_VERSION}-pgrouting",
}
USER = "iia"
DBNAME = "iia"


class ClusterError(RuntimeError):
    """The local cluster cannot be set up or started; the message says what to do."""


def missing_packages() -> list[str]:
    """Debian packages the local cluster needs that are not installed."""
    missing = []
    if not (PG_BIN / "initdb").exists():
        missing.append(PACKAGES["initdb"])
    if not (EXTENSION_DIR / "postgis.control").exists():
        missing.append(PACKAGES["postgis"])
    if not (EXTENSION_DIR / "pgrouting.control").exists():
        missing.append(PACKAGES["pgrouting"])
    return missing


#: How long apt-get waits for the package manager's locks, which unattended upgrades hold for
#: minutes on a freshly booted Ubuntu machine.
APT_LOCK_TIMEOUT_S = 600
_LOCKED = ("Could not get lock", "Unable to lock", "is another process using it")


def apt_commands(packages: list[str]) -> list[list[str]]:
    """`apt-get update` and `apt-get install` of `packages`, waiting for the dpkg lock."""
    wait = ["-o", f"DPkg::Lock::Timeout={APT_LOCK_TIMEOUT_S}"]
    return [
        ["apt-get", *wait, "update", "-qq"],
        ["apt-get", *wait, "install", "-y", "-qq", *packages],
    ]


def run_apt(step: list[str], timeout_s: float = APT_LOCK_TIMEOUT_S, poll_s: float = 5.0) -> None:
    """Run an apt-get command; while another process holds a lock that DPkg::Lock::Timeout
    does not cover (apt-get update's lists lock on older apt), retry until `timeout_s`."""
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    deadline = time.monotonic() + timeout_s
    while True:
        done = subprocess.run(step, env=env, capture_output=True, text=True)
        if done.returncode == 0:
            return
        locked = any(m in done.stderr for m in _LOCKED)
        if not locked or time.monotonic() + poll_s > deadline:
            raise ClusterError(f"`{' '.join(step)}` failed:\n{done.stderr[-2000:]}")
        time.sleep(poll_s)


def ensure_packages() -> None:
    """Install the missing Debian packages when we can, else say exactly what is missing."""
    missing = missing_packages()
    if not missing:
        return
    command = "apt-get update && apt-get install -y " + " ".join(missing)
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        raise ClusterError(
            f"missing Debian packages: {', '.join(missing)}. Install them with: sudo {command} "
            "(or set IIA_DATABASE_URL to an existing PostGIS + pgRouting server)"
        )
    for step in apt_commands(missing):
        run_apt(step)
    if still := missing_packages():
        raise ClusterError(f"installed, yet still missing: {', '.join(still)}")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def port_in_use(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


class LocalCluster:
    """The cluster in `state_dir`: `pgdata/`, `db.env` (port, password), `postgres.log`."""

    def __init__(self, state_dir: Path) -> None:
        self.state_dir = state_dir.resolve()
        self.env_file = self.state_dir / "db.env"
        self.pgdata = self.state_dir / "pgdata"
        if self.env_file.exists() and (where := self._config().get("PGDATA")):
            # a state folder moved as a whole (e.g. a checkout's .iia/ into the user data
            # directory) records its old place: its own pgdata/ wins over a missing one
            if Path(where).exists() or not self.pgdata.exists():
                self.pgdata = Path(where)
        self.log_file = self.pgdata.parent / "postgres.log"

    # -- configuration ----------------------------------------------------------------------
    def _config(self) -> dict[str, str]:
        if not self.env_file.exists():
            raise ClusterError(f"no local cluster in {self.state_dir}: run `iia db start` first")
        pairs = (
            line.split("=", 1) for line in self.env_file.read_text().splitlines() if "=" in line
        )
        return {k.strip(): v.strip() for k, v in pairs}

    def _write_config(self, port: int, password: str) -> None:
        self.env_file.write_text(f"PORT={port}\nPASSWORD={password}\nPGDATA={self.pgdata}\n")
        self.env_file.chmod(0o600)

    def url(self, dbname: str = DBNAME) -> str:
        cfg = self._config()
        return f"postgresql://{USER}:{cfg['PASSWORD']}@127.0.0.1:{cfg['PORT']}/{dbname}"

    # -- running commands as the right OS user -------------------------------------------------
    def _owner(self) -> str | None:
        """The OS user to run the server as: `postgres` when we are root, else ourselves."""
        if os.geteuid() != 0:
            return None
        try:
            pwd.getpwnam("postgres")
        except KeyError as exc:
            raise ClusterError("running as root but there is no `postgres` OS user") from exc
        return "postgres"

    def _run(
        self, args: list[str], check: bool = True, env: dict[str, str] | None = None
    ) -> subprocess.CompletedProcess[str]:
        owner = self._owner()
        cmd = ["runuser", "-u", owner, "--", *args] if owner else args
        done = subprocess.run(cmd, capture_output=True, text=True, cwd="/", env=env)
        if check and done.returncode != 0:
            raise ClusterError(
                f"`{' '.join(args)}` failed:\n{(done.stderr or done.stdout)[-2000:]}"
            )
        return done

    def _chown(self, path: Path) -> None:
        owner = self._owner()
        if owner:
            info = pwd.getpwnam(owner)
            os.chown(path, info.pw_uid, info.pw_gid)

    # -- lifecycle ------------------------------------------------------------------------------
    def initialised(self) -> bool:
        return (self.pgdata / "PG_VERSION").exists() and self.env_file.exists()

    def running(self) -> bool:
        if not self.pgdata.exists():
            return False
        return (
            self._run(
                [str(PG_BIN / "pg_ctl"), "-D", str(self.pgdata), "status"], check=False
            ).returncode
            == 0
        )

    def init(self) -> None:
        """Create the data directory with initdb (once)."""
        self.state_dir.mkdir(parents=True, exist_ok=True)
        if self.initialised():
            return
        self._place_pgdata()
        password = secrets.token_urlsafe(18)
        pwfile = self.pgdata.parent / "pwfile"
        pwfile.write_text(password + "\n")
        self._chown(pwfile)
        try:
            self._run(
                [
                    str(PG_BIN / "initdb"),
                    "-D",
                    str(self.pgdata),
                    "-U",
                    USER,
                    f"--pwfile={pwfile}",
                    "--auth-host=scram-sha-256",
                    "--auth-local=scram-sha-256",
                    "-E",
                    "UTF8",
                    "--locale=C.UTF-8",
                ]
            )
        except ClusterError as exc:
            if "Permission denied" in str(exc) or "could not change directory" in str(exc):
                raise ClusterError(
                    f"the `postgres` OS user cannot use {self.state_dir}; set IIA_STATE_DIR to a "
                    "directory it can reach (e.g. /var/tmp/iia)"
                ) from exc
            raise
        finally:
            pwfile.unlink(missing_ok=True)
        port = free_port()
        with (self.pgdata / "postgresql.auto.conf").open("a") as conf:
            conf.write(
                "listen_addresses = '127.0.0.1'\n"
                "unix_socket_directories = ''\n"
                f"port = {port}\n"
                "max_connections = 200\n"
                "shared_buffers = '1GB'\n"
                "work_mem = '32MB'\n"
                "maintenance_work_mem = '512MB'\n"
                "max_wal_size = '4GB'\n"
                "checkpoint_timeout = '15min'\n"
            )
        self._write_config(port, password)

    def _place_pgdata(self) -> None:
        """Create an empty data directory the server's OS user can reach.

        A checkout under a private folder (mode 0700, owned by root) is not reachable by
        `postgres`; then the data directory goes under /var/tmp, named after the state dir.
        """
        import hashlib

        for candidate in (
            self.state_dir / "pgdata",
            Path("/var/tmp")
            / f"iia-{hashlib.sha1(str(self.state_dir).encode()).hexdigest()[:10]}"
            / "pgdata",
        ):
            if candidate.exists():
                shutil.rmtree(candidate)
            candidate.parent.mkdir(parents=True, exist_ok=True)
            candidate.mkdir(mode=0o700)
            self._chown(candidate)
            if candidate.parent != self.state_dir:
                self._chown(candidate.parent)
            if self._run(["test", "-w", str(candidate)], check=False).returncode == 0:
                self.pgdata = candidate
                self.log_file = candidate.parent / "postgres.log"
                return
            shutil.rmtree(candidate)
        raise ClusterError(
            f"the server's OS user cannot reach {self.state_dir}; set IIA_STATE_DIR to a "
            "directory it can reach"
        )

    def _set_port(self, port: int) -> None:
        conf = self.pgdata / "postgresql.auto.conf"
        lines = [ln for ln in conf.read_text().splitlines() if not ln.startswith("port =")]
        lines.append(f"port = {port}")
        conf.write_text("\n".join(lines) + "\n")
        cfg = self._config()
        self._write_config(port, cfg["PASSWORD"])

    def start(self) -> str:
        """Install what is missing, initialise once, start if stopped; return the URL."""
        ensure_packages()
        self.init()
        if not self.running():
            if port_in_use(int(self._config()["PORT"])):
                self._set_port(free_port())
            if not self.log_file.exists():
                self.log_file.touch()
            self._chown(self.log_file)
            self._run(
                [
                    str(PG_BIN / "pg_ctl"),
                    "-D",
                    str(self.pgdata),
                    "-l",
                    str(self.log_file),
                    "-w",
                    "-t",
                    "60",
                    "start",
                ]
            )
            self._wait_ready()
        self._ensure_database()
        return self.url()

    def _wait_ready(self, timeout_s: float = 30.0) -> None:
        import psycopg

        deadline = time.monotonic() + timeout_s
        while True:
            try:
                with psycopg.connect(self.url("postgres"), connect_timeout=3):
                    return
            except psycopg.OperationalError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def _ensure_database(self) -> None:
        import psycopg

        with psycopg.connect(self.url("postgres"), autocommit=True) as conn:
            exists = conn.execute(
                "SELECT 1 FROM pg_database WHERE datname = %s", (DBNAME,)
            ).fetchone()
            if not exists:
                conn.execute(f'CREATE DATABASE "{DBNAME}"')  # constant identifier

    def stop(self) -> bool:
        """Stop the server if it runs; True when it was running."""
        if not self.running():
            return False
        self._run([str(PG_BIN / "pg_ctl"), "-D", str(self.pgdata), "-m", "fast", "-w", "stop"])
        return True
