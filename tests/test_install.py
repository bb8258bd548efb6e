"""The package installs: `pip install .` (not editable) into a fresh virtualenv, then
`iia migrate` and `iia up` from a folder outside the checkout work, reading the migrations,
SQL, demo data, docs and viewer from the installed package; and where the local cluster's
state goes (docs/guide.md, "Installing").

The virtualenv borrows the test interpreter's site-packages for the dependencies (a `.pth`
line) and builds without build isolation from no index, so the test needs no network."""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import sysconfig
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

import httpx
import psycopg
import pytest
from psycopg import sql
from psycopg.conninfo import make_conninfo

from service import resources
from service.localdb import free_port
from service.settings import Settings
from tests.support.database import admin_url

ROOT = Path(__file__).resolve().parent.parent
#: `IIA_TEST_INSTALL_FROM_INDEX=1` (.ci/run sets it): a virtualenv of its own, with the build
#: backend and every dependency from the package index, as a user's `pip install .` gets
#: them; it finds a dependency pyproject.toml does not declare (and needs the network).
FROM_INDEX = os.environ.get("IIA_TEST_INSTALL_FROM_INDEX") == "1"
BUILD_LITTER = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build")


def test_the_shipped_folders_are_the_checkouts_when_run_from_it() -> None:
    assert resources.source_checkout() == ROOT
    for name in ("migrations", "sql", "data", "docs"):
        assert resources.shipped(name) == ROOT / name
    assert (resources.viewer_dir() / "index.html").is_file()


def test_every_python_package_is_listed_in_pyproject() -> None:
    """pyproject.toml lists the packages (the shipped folders are mapped into `service`, so
    setuptools cannot find them): a new subpackage must be added there, or a wheel lacks it."""
    import tomllib

    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    mapped = set(setuptools["package-dir"])
    on_disk = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("service", "loaders")
        for p in (ROOT / top).rglob("__init__.py")
    }
    assert set(setuptools["packages"]) - mapped == on_disk
    assert {setuptools["package-dir"][m] for m in mapped} == {"migrations", "sql", "data", "docs"}


def test_the_state_goes_to_the_user_data_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert resources.user_data_dir() == tmp_path / "xdg" / "iia"
    monkeypatch.setenv("XDG_DATA_HOME", "relative/ignored")  # the XDG spec: absolute only
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert resources.user_data_dir() == tmp_path / "home" / ".local" / "share" / "iia"
    monkeypatch.setenv("IIA_STATE_DIR", str(tmp_path / "mine"))
    assert Settings().state_dir == tmp_path / "mine"


def test_a_checkout_with_a_cluster_in_dot_iia_keeps_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The state of a cluster made before the move stays where it is, and is found there."""
    checkout = tmp_path / "checkout"
    (checkout / "service").mkdir(parents=True)
    (checkout / "migrations").mkdir()
    monkeypatch.setattr(resources, "_package_dir", lambda: checkout / "service")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert resources.default_state_dir() == tmp_path / "xdg" / "iia"
    (checkout / ".iia").mkdir()
    (checkout / ".iia" / "db.env").write_text("PORT=5999\nPASSWORD=x\n")
    assert resources.default_state_dir() == checkout / ".iia"
    monkeypatch.setattr(resources, "_package_dir", lambda: tmp_path / "site" / "service")
    assert resources.source_checkout() is None  # an installed package has no checkout


def test_a_moved_state_folder_finds_its_own_data_directory(tmp_path: Path) -> None:
    """db.env records the data directory's absolute path; moved with its folder, the
    recorded one is gone and the folder's own `pgdata/` is used."""
    from service.localdb import LocalCluster

    state = tmp_path / "moved"
    (state / "pgdata").mkdir(parents=True)
    (state / "db.env").write_text(f"PORT=5999\nPASSWORD=x\nPGDATA={tmp_path / 'old' / 'pgdata'}\n")
    assert LocalCluster(state).pgdata == state / "pgdata"
    (tmp_path / "elsewhere" / "pgdata").mkdir(parents=True)  # placed apart (/var/tmp) and there
    (state / "db.env").write_text(
        f"PORT=1\nPASSWORD=x\nPGDATA={tmp_path / 'elsewhere' / 'pgdata'}\n"
    )
    assert LocalCluster(state).pgdata == tmp_path / "elsewhere" / "pgdata"


@contextmanager
def empty_database() -> Iterator[str]:
    """A new database without the schema (for `iia migrate`), dropped afterwards."""
    admin = admin_url()
    name = f"iia_install_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(name)))
    try:
        yield make_conninfo(admin, dbname=name)
    finally:
        with psycopg.connect(admin, autocommit=True) as conn:
            conn.execute(
                sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name))
            )


def dockerfile_sources() -> list[str]:
    """What the Dockerfile's build stage copies: all a build of the package reads."""
    sources: list[str] = []
    for line in (ROOT / "Dockerfile").read_text().splitlines():
        if line.startswith("FROM") and sources:
            break  # the build stage's copies only
        if line.startswith("COPY ") and "--from" not in line:
            sources += line.split()[1:-1]
    return sources


def test_compose_runs_the_built_image_and_installs_nothing_at_start() -> None:
    import yaml

    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    service = compose["services"]["service"]
    assert service["build"] == "." and "volumes" not in service
    assert "pip" not in str(service.get("command", ""))
    assert dockerfile_sources() == ["pyproject.toml", "README.md", "service", "loaders",
                                    "migrations", "sql", "data", "docs"]  # fmt: skip
    assert '"iia", "up"' in (ROOT / "Dockerfile").read_text()


def make_venv(where: Path) -> Path:
    """A virtualenv whose dependencies are this interpreter's (no pip, no downloads), or
    with FROM_INDEX an empty one with pip; its python."""
    pip = [] if FROM_INDEX else ["--without-pip"]
    subprocess.run([sys.executable, "-m", "venv", *pip, str(where)], check=True)
    python = where / "bin" / "python"
    if FROM_INDEX:
        return python
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()  # fmt: skip
    # plain path lines: the borrowed folder's own .pth files (an editable install) do not run
    borrowed = [*site.getsitepackages(), sysconfig.get_paths()["purelib"]]
    Path(purelib, "borrowed.pth").write_text("\n".join(dict.fromkeys(borrowed)) + "\n")
    return python


def _env(home: Path, url: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "IIA_"))}
    return dict(env, HOME=str(home), IIA_DATABASE_URL=url)


@pytest.mark.slow
def test_pip_install_then_migrate_and_up_outside_the_checkout(tmp_path: Path) -> None:
    source = tmp_path / "source"
    source.mkdir()
    for name in dockerfile_sources():
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, source / name, ignore=BUILD_LITTER)
        else:
            shutil.copy2(ROOT / name, source / name)
    python = make_venv(tmp_path / "venv")
    # the Dockerfile's two steps: build a wheel, install it
    offline = [] if FROM_INDEX else ["--no-build-isolation", "--no-index"]
    wheels = tmp_path / "wheels"
    _pip(python, "wheel", "--no-deps", *offline, "--wheel-dir", str(wheels), str(source))
    [wheel] = wheels.glob("*.whl")
    deps = [] if FROM_INDEX else ["--no-deps", "--ignore-installed"]
    _pip(python, "install", *deps, *offline, str(wheel))
    shutil.rmtree(source)  # nothing may read the sources from here on
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    iia = str(tmp_path / "venv" / "bin" / "iia")
    with empty_database() as url:
        env = _env(tmp_path / "home", url)
        where = subprocess.run(
            [str(python), "-c", "import service.resources as r; print(r.shipped('sql'))"],
            env=env, cwd=elsewhere, capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip
        assert Path(where).is_relative_to(tmp_path / "venv"), where
        migrated = subprocess.run([iia, "migrate"], env=env, cwd=elsewhere, capture_output=True,
                                  text=True, timeout=1800)  # fmt: skip
        assert migrated.returncode == 0, migrated.stderr[-3000:]
        with psycopg.connect(url) as conn:
            versions = conn.execute("SELECT count(*) FROM iia_meta.schema_migration").fetchone()
        assert versions == (len(list((ROOT / "migrations").glob("*.sql"))),)
        port = free_port()
        with _running([iia, "up", "--host", "127.0.0.1", "--port", str(port)], env, elsewhere):
            base = f"http://127.0.0.1:{port}"
            _wait_ready(base, timeout_s=600)
            assert "<html" in httpx.get(base + "/", follow_redirects=True).text.lower()
            guide = httpx.get(base + "/guide/guide.md")
            assert guide.status_code == 200 and guide.text.startswith("#")
            altona = httpx.get(base + "/terrains/altona").json()
            assert altona["route_configs"] == 8
            profile = httpx.get(base + "/profiles/realistic-walker")
            assert profile.status_code == 200
        with psycopg.connect(url) as conn:
            walks = conn.execute(
                "SELECT count(*) FROM iia.terrain WHERE name LIKE 'walk-%%'"
            ).fetchone()
        assert walks == (3,)
    assert not (tmp_path / "home").exists()  # IIA_DATABASE_URL set: no local cluster made


def _pip(python: Path, *args: str) -> None:
    done = subprocess.run([str(python), "-m", "pip", "-q", *args], capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]


@contextmanager
def _running(cmd: list[str], env: dict[str, str], cwd: Path) -> Iterator[None]:
    """`cmd` in the background, stopped on exit; its stderr shown when the body fails."""
    log = cwd / "stderr.log"
    with log.open("w") as err:
        proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=err)
    try:
        yield
    except BaseException:
        print(log.read_text()[-3000:], file=sys.stderr)
        raise
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def _wait_ready(base: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with suppress(httpx.TransportError):
            if httpx.get(base + "/ready", timeout=2).status_code == 200:
                return
        time.sleep(0.5)
    raise AssertionError(f"{base}/ready did not answer 200 within {timeout_s} s")
