#!/usr/bin/env bash
# Lint, format and type checks of all the project's Python: ruff check, ruff format --check
# and mypy (its files are set in pyproject.toml). scripts/test.sh runs this before the tests;
# the pre-commit hooks run the same tools. Runs all three, then fails if any failed.
set -uo pipefail
cd "$(dirname "$0")/.."
bin=.venv/bin
failed=()
"$bin/ruff" check . || failed+=("ruff check      (fix most with: .venv/bin/ruff check --fix .)")
"$bin/ruff" format --check . || failed+=("ruff format     (fix with: .venv/bin/ruff format .)")
"$bin/mypy" || failed+=("mypy            (see the errors above)")
if [ "${#failed[@]}" -gt 0 ]; then
  {
    echo
    echo "scripts/lint.sh: these checks failed:"
    printf '  - %s\n' "${failed[@]}"
  } >&2
  exit 1
fi
echo "ruff check, ruff format --check, mypy: all passed"
