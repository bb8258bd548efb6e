#!/usr/bin/env bash
# Install what the project needs (idempotent): a virtualenv with the package, the Debian
# packages of PostgreSQL 15 + PostGIS 3 + pgRouting 3, a running local cluster, the schema.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
# apt-get waits for the dpkg lock: unattended upgrades hold it on a freshly booted Ubuntu.
APT_WAIT=(-o DPkg::Lock::Timeout=600)
if [ ! -x .venv/bin/python ]; then
  if ! "$PY" -m venv .venv 2>/dev/null; then
    # Debian and Ubuntu ship venv apart (python3-venv).
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
      apt-get "${APT_WAIT[@]}" update -qq
      DEBIAN_FRONTEND=noninteractive apt-get "${APT_WAIT[@]}" install -y -qq python3-venv
      rm -rf .venv
      "$PY" -m venv .venv
    else
      echo "error: '$PY -m venv' failed; install python3-venv (sudo apt-get install python3-venv)" >&2
      exit 1
    fi
  fi
fi
# jq: the user's guide takes run ids from JSON output with it (docs/guide.md).
if ! command -v jq >/dev/null && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  apt-get "${APT_WAIT[@]}" update -qq
  DEBIAN_FRONTEND=noninteractive apt-get "${APT_WAIT[@]}" install -y -qq jq
fi
stamp=.venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)
if [ ! -f "$stamp" ]; then
  .venv/bin/pip install -q --upgrade pip
  .venv/bin/pip install -q -e ".[dev]"
  touch "$stamp"
fi
if [ -z "${IIA_DATABASE_URL:-}" ]; then
  .venv/bin/iia db start
fi
.venv/bin/iia migrate
# Headless Chromium for the viewer's browser tests (tests/test_viewer_browser.py), from
# Debian's packages like PostgreSQL; skipped without root or apt (the tests then skip).
if [ ! -x /usr/bin/chromium ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  DEBIAN_FRONTEND=noninteractive apt-get "${APT_WAIT[@]}" update -qq || true
  DEBIAN_FRONTEND=noninteractive apt-get "${APT_WAIT[@]}" install -y -qq chromium \
    || echo "setup.sh: could not install chromium; the browser tests will skip" >&2
fi
