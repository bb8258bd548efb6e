"""Setup on a fresh machine: apt-get waits for the package manager's lock (unattended upgrades
hold it on a fresh Ubuntu), and the package metadata builds without deprecation warnings."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from service.localdb import APT_LOCK_TIMEOUT_S, ClusterError, apt_commands, run_apt

ROOT = Path(__file__).resolve().parent.parent


def test_every_apt_get_waits_for_the_lock() -> None:
    for step in apt_commands(["postgresql-15-postgis-3"]):
        assert step[:3] == ["apt-get", "-o", f"DPkg::Lock::Timeout={APT_LOCK_TIMEOUT_S}"], step
    assert APT_LOCK_TIMEOUT_S >= 600
    for script in sorted((ROOT / "scripts").glob("*.sh")):
        for line in script.read_text().splitlines():
            if re.search(r"^\s*(DEBIAN_FRONTEND=\S+ )?apt-get\b", line):
                assert '"${APT_WAIT[@]}"' in line, (script.name, line)
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    assert "APT_WAIT=(-o DPkg::Lock::Timeout=600)" in setup


def _stub(tmp_path: Path, failures: int, message: str) -> Path:
    """An executable that fails `failures` times with `message` on stderr, then succeeds."""
    stub = tmp_path / "apt-stub"
    count = tmp_path / "count"
    count.write_text("0")
    stub.write_text(
        "#!/usr/bin/env bash\n"
        f"n=$(cat {count}); echo $((n + 1)) > {count}\n"
        f'if [ "$n" -lt {failures} ]; then echo "{message}" >&2; exit 100; fi\n'
    )
    stub.chmod(0o755)
    return stub


def test_apt_retries_while_a_lock_is_held_and_fails_otherwise(tmp_path: Path) -> None:
    locked = "E: Could not get lock /var/lib/apt/lists/lock. It is held by process 4242"
    stub = _stub(tmp_path, 2, locked)
    run_apt([str(stub), "update"], timeout_s=5, poll_s=0.05)
    assert (tmp_path / "count").read_text().strip() == "3"  # two refusals, then done
    stub = _stub(tmp_path, 1000, locked)
    with pytest.raises(ClusterError, match="Could not get lock"):
        run_apt([str(stub), "update"], timeout_s=0.3, poll_s=0.05)
    stub = _stub(tmp_path, 1, "E: Unable to locate package postgresql-15-nope")
    with pytest.raises(ClusterError, match="Unable to locate package"):
        run_apt([str(stub), "install"], timeout_s=5, poll_s=0.05)
    assert (tmp_path / "count").read_text().strip() == "1"  # not a lock: no retry


def test_the_licence_is_an_spdx_expression_with_a_setuptools_that_takes_it() -> None:
    """The table form `{ text = "MIT" }` made setuptools warn three times per build."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert meta["project"]["license"] == "MIT"
    [setuptools] = [r for r in meta["build-system"]["requires"] if r.startswith("setuptools")]
    assert setuptools == "setuptools>=77"
