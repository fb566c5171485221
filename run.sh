#!/usr/bin/env bash
# Sets up a local virtual environment (.venv) and runs one job:
#   bash run.sh demo [ARGS...]   the main job on built-in data (`jaxinterp demo`)
#   bash run.sh test [ARGS...]   formatting, lint, type check and the test suite
# Nothing needs to be installed by hand: Python >= 3.11 with venv is enough.
set -euo pipefail
cd "$(dirname "$0")"
job="${1:-}"
shift || true
PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
extras=""
[ "$job" = "test" ] && extras="[test]"
stamp=".venv/.installed${extras}"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    .venv/bin/python -m pip install --quiet --upgrade pip
    .venv/bin/python -m pip install --quiet -e ".${extras}"
    touch "$stamp"
fi
case "$job" in
    demo)
        exec .venv/bin/jaxinterp demo "$@"
        ;;
    test)
        .venv/bin/ruff format --check jaxinterp tests benchmarks notebooks
        .venv/bin/ruff check jaxinterp tests benchmarks notebooks
        .venv/bin/mypy jaxinterp
        # Two or more workers (one per core), each test file on one of them, so that a module's
        # shared compiled interpolators are compiled once; the files handed out longest first
        # (the order of tests/conftest.py's LONGEST_FIRST, not xdist's by number of tests).
        exec .venv/bin/python -m pytest -n auto --dist loadfile --no-loadscope-reorder "$@"
        ;;
    *)
        echo "usage: bash run.sh demo|test [ARGS...]" >&2
        exit 2
        ;;
esac
