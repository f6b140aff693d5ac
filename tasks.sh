#!/usr/bin/env bash
# Set-up and everyday tasks; needs only python3.  Usage: bash tasks.sh {setup|run|test} [args]
set -euo pipefail
cd "$(dirname "$0")"
VENV=.venv

setup() {
  if [ ! -x "$VENV/bin/python" ]; then python3 -m venv "$VENV"; fi
  "$VENV/bin/python" -m pip install --quiet --upgrade pip
  # The dask extra lets the tests run the uncertainty checks on a Dask local cluster.
  "$VENV/bin/python" -m pip install --quiet -e ".[test,dask]"
  # The example law plugin (README "Add your own law"); the tests select it by name.
  "$VENV/bin/python" -m pip install --quiet -e plugins/orientflow-saturating-law
}

case "${1:-}" in
  setup) setup ;;
  run) shift; setup; "$VENV/bin/python" -m orientflow "$@" ;;
  test)
    shift; setup
    "$VENV/bin/ruff" check .
    "$VENV/bin/python" -m pytest -q "$@" ;;
  *) echo "usage: bash tasks.sh {setup|run|test} [args]" >&2; exit 2 ;;
esac
