#!/usr/bin/env bash
# Set-up and everyday tasks; needs only python3.
# Usage: bash tasks.sh {setup|run|test|fast|figures|readme|regression} [args]
set -euo pipefail
cd "$(dirname "$0")"
VENV=.venv
# Optional extras the tests use: the submitit launcher (README "On a cluster") and pandas
# (orientflow.compare.load_runs(..., as_frame=True)).
# dask: the tests run the uncertainty checks on a Dask local cluster (docs/fitting.md).
# imaging: orientflow-measure's velocimetry and TIFF reading (docs/imaging.md).
EXTRAS="test,submitit,pandas,dask,imaging"
PLUGIN=plugins/orientflow-saturating-law
STAMP="$VENV/.orientflow-installed"

install_key() {
  # What the installation depends on: both pyproject files and the extras.
  python3 -c 'import hashlib, sys
digest = hashlib.sha256()
for name in sys.argv[2:]:
    with open(name, "rb") as handle:
        digest.update(handle.read())
print(digest.hexdigest(), sys.argv[1])' "$EXTRAS" pyproject.toml "$PLUGIN/pyproject.toml"
}

setup() {
  if [ ! -x "$VENV/bin/python" ]; then python3 -m venv "$VENV"; fi
  local key
  key="$(install_key)"
  # Reinstall only when a pyproject.toml changed (the install is editable: code changes
  # need none); delete the stamp, or the .venv, to force one.
  if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$key" ]; then return 0; fi
  rm -f "$STAMP"
  "$VENV/bin/python" -m pip install --quiet --upgrade pip
  "$VENV/bin/python" -m pip install --quiet -e ".[$EXTRAS]"
  # The example law plugin (README "Add your own law"); the tests select it by name.
  "$VENV/bin/python" -m pip install --quiet -e "$PLUGIN"
  echo "$key" > "$STAMP"
}

case "${1:-}" in
  setup) setup ;;
  run) shift; setup; "$VENV/bin/python" -m orientflow "$@" ;;
  # Everything CI runs: ruff, mypy on orientflow/, then every test, the slow ones included.
  test)
    shift; setup
    "$VENV/bin/ruff" check .
    "$VENV/bin/mypy"
    # Two workers (the CI machine's two cores); a test file stays on one worker, so its
    # module fixtures are built once (docs/testing.md, measured times).
    "$VENV/bin/python" -m pytest -q -m "slow or not slow" -n 2 --dist loadfile "$@" ;;
  # The quick loop while developing: ruff, then the tests not marked slow (docs/testing.md).
  fast)
    shift; setup
    "$VENV/bin/ruff" check .
    "$VENV/bin/python" -m pytest -q "$@" ;;
  # The screenshots in docs/figures/ (docs/make_figures.py; chromium renders the report).
  figures) shift; setup; "$VENV/bin/python" docs/make_figures.py "$@" ;;
  # Every command of the README and docs/running.md, fits to the end (docs/readme_commands.py --help).
  readme) shift; setup; "$VENV/bin/python" docs/readme_commands.py "$@" ;;
  # Before a release: every scheme's numpy path against an older commit, alternating processes
  # pinned to one core; exit status 1 if one is slower (docs/speed.md "Regression guard").
  regression)
    shift; setup; commit="${1:?usage: bash tasks.sh regression COMMIT [regression.py options]}"
    shift; taskset -c 0 nice "$VENV/bin/python" benchmarks/regression.py --commit "$commit" "$@" ;;
  *) echo "usage: bash tasks.sh {setup|run|test|fast|figures|readme|regression} [args]" >&2; exit 2 ;;
esac
