#!/usr/bin/env bash
# Run the whole suite. Installs what the tests need first; fails on any failure and on
# "no tests collected" (pytest exit code 5), so nothing can pass silently.
set -euo pipefail
cd "$(dirname "$0")/.."
export UV_SYSTEM_CERTS="${UV_SYSTEM_CERTS:-1}"
export PATH="$PWD/.bootstrap/bin:$HOME/.local/bin:$PATH"

bash scripts/bootstrap-uv.sh
uv sync --frozen --compile-bytecode --extra ray  # Ray: the population study's cluster engine is tested

# The compiled 1 kHz loop (mypyc): the suite tests what `make run` serves, and requires it
uv run --frozen python scripts/build_native.py
export REACHASSIST_REQUIRE_NATIVE=1

# A real PostgreSQL for the DB-backed tests (they run on SQLite and on PostgreSQL).
bash scripts/ensure-postgres.sh

# Chromium and poppler for the tests, and the dashboard: locked npm packages, built (the browser tests
# use the build; the suite runs vitest and checks the generated API client).
bash scripts/ensure-test-tools.sh
(cd frontend && npm ci --no-audit --no-fund --loglevel=error && npm run build --silent)

# Lint is part of the suite: a change that breaks style or types fails CI.
uv run --frozen ruff check .
uv run --frozen ruff format --check .
uv run --frozen mypy
(cd frontend && npm run lint --silent)  # Biome: the dashboard's lint and format check

# Two pytest workers (pytest-xdist) on a 2-core machine, or one a core: most tests wait on a
# server, a browser or a real-time session, so the suite takes ~40 % of its serial time. A file's
# tests stay on one worker (--dist loadfile: its module fixtures are made once; the Ray tests
# share one machine-wide cluster file). Every test has its own database, data folder and ports.
# The tests that assert a wall-clock bound (marker "timing": e-stop latency, the watchdogs,
# pacing, equal log-in times) then run alone, in one process, as they would on a quiet machine.
# PYTEST_WORKERS=0 runs the whole suite in one process, in one pass.
WORKERS="${PYTEST_WORKERS:-auto}"

# each pass's JUnit report, for the slowest tests printed at the end (scripts/slowest.py)
REPORTS="test-artifacts/junit"
rm -rf "$REPORTS" && mkdir -p "$REPORTS"
PASS=0
# at the end of the run, passed or failed: its slowest tests (issue 33: what makes CI slow)
trap 'uv run --frozen python scripts/slowest.py 15 "$REPORTS"/*.xml || true' EXIT

run_pytest() {
  set +e
  PASS=$((PASS + 1))
  if [ "$WORKERS" = "0" ]; then
    uv run --frozen pytest --junitxml="$REPORTS/pass-$PASS.xml" "$@"
    local rc=$?
  else
    uv run --frozen pytest -n "$WORKERS" --dist loadfile -m "not timing" \
      --junitxml="$REPORTS/pass-$PASS-parallel.xml" "$@"
    local rc=$?
    uv run --frozen pytest -m timing --junitxml="$REPORTS/pass-$PASS-timing.xml" "$@"
    local rc_timing=$?
    # "no tests collected" (5) in one pass is fine when the other ran tests
    if { [ "$rc" -eq 0 ] || [ "$rc" -eq 5 ]; } && [ "$rc_timing" -ne 5 ]; then rc=$rc_timing; fi
  fi
  set -e
  if [ "$rc" -eq 5 ]; then
    echo "pytest collected no tests: failing" >&2
    exit 1
  fi
  [ "$rc" -eq 0 ] || exit "$rc"
}

run_pytest "$@"
# the controllers and the safety envelope (property tests included) once more as Python: the
# loop runs so whenever the compiled build is missing or stale. In one process, in one pass:
# these ~150 tests take seconds, less than starting the workers and a second pass would
if [ "$#" -eq 0 ]; then
  WORKERS=0 REACHASSIST_NATIVE=0 REACHASSIST_REQUIRE_NATIVE=0 run_pytest -q tests/controller tests/safety
fi
