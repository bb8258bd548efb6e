#!/usr/bin/env bash
# Set everything up, run the lint and type checks (scripts/lint.sh), then the test suite
# against a disposable database. `--fast` skips the tests marked slow (an inner loop of a few
# minutes); every other argument goes to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
pytest_args=()
for arg in "$@"; do
  if [ "$arg" = "--fast" ]; then
    pytest_args+=(-m "not slow")
  else
    pytest_args+=("$arg")
  fi
done
bash scripts/setup.sh
if ! bash scripts/lint.sh; then
  echo "scripts/test.sh: the lint and type checks failed (above); the tests were not run." >&2
  exit 1
fi
exec .venv/bin/pytest -q -n "${IIA_TEST_WORKERS:-2}" ${pytest_args[@]+"${pytest_args[@]}"}
