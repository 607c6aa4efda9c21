#!/usr/bin/env bash
# Set up gmnn on a fresh machine with only Python and the package registries:
# a virtual environment in .venv with the locked dependencies and gmnn installed editable.
#
#   bash scripts/setup.sh                 # dependencies, test and lint tools, loggers, AEDAT4, SLURM launcher
#   bash scripts/setup.sh --with-cluster  # + torch-cluster (compiled once, ~13 min on 2 cores, then cached)
#
# It prints a few lines; pip's own output goes to a log file that is shown (its end)
# only when a step fails.
# Environment: PYTHON (default python3), GMNN_VENV (default .venv),
# GMNN_WHEEL_CACHE (default ~/.cache/gmnn/wheels) for the built torch-cluster wheel.
set -euo pipefail
cd "$(dirname "$0")/.."
start=$SECONDS
LOG=$(mktemp "${TMPDIR:-/tmp}/gmnn-setup.XXXXXX.log")

quiet() {  # run a step with its output in $LOG; on failure show the end of it and stop
  if ! "$@" >>"$LOG" 2>&1; then
    echo "setup: FAILED: $*" >&2
    tail -n 40 "$LOG" >&2
    echo "setup: full log: $LOG" >&2
    exit 1
  fi
}

with_cluster=0
for arg in "$@"; do
  case "$arg" in
    --with-cluster) with_cluster=1 ;;
    *) echo "setup.sh: unknown option $arg (known: --with-cluster)" >&2; exit 2 ;;
  esac
done

PYTHON=${PYTHON:-python3}
VENV=${GMNN_VENV:-.venv}
LOCK=requirements/lock.txt

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV with $($PYTHON --version)"
  "$PYTHON" -m venv "$VENV"
fi
PY="$VENV/bin/python"
quiet "$PY" -m pip install --upgrade pip setuptools wheel
echo "setup: installing gmnn (editable) and the locked dependencies of $LOCK: torch (several GB with its CUDA"
echo "       libraries the first time), torch-geometric, Lightning, Hydra; test and lint tools, loggers, AEDAT4, SLURM launcher"
quiet "$PY" -m pip install -c "$LOCK" -e ".[test,lint,loggers,aedat,launchers]"

if [ "$with_cluster" = 1 ]; then
  # pip's own cache does not know which torch a wheel was built against, and a
  # wheel built for another torch fails at import; so keep built wheels under a
  # folder named after the torch version and reuse them from there.
  torch_version=$("$PY" -c 'import torch; print(torch.__version__)')
  cluster_version=$(grep -i '^torch-cluster==' "$LOCK" | cut -d= -f3)
  cache=${GMNN_WHEEL_CACHE:-$HOME/.cache/gmnn/wheels}/torch-$torch_version
  mkdir -p "$cache"
  if ! ls "$cache"/torch_cluster-"$cluster_version"-*.whl >/dev/null 2>&1; then
    echo "setup: building torch-cluster $cluster_version against torch $torch_version (about 13 min on 2 cores, once; then cached in $cache)"
    tmp=$(mktemp -d)
    if MAX_JOBS=${MAX_JOBS:-2} "$PY" -m pip wheel --no-build-isolation --no-deps \
         "torch-cluster==$cluster_version" -w "$tmp" >>"$LOG" 2>&1; then
      mv "$tmp"/torch_cluster-*.whl "$cache"/
    else
      echo "setup: WARNING: torch-cluster failed to build (log: $LOG); its backend will be skipped" >&2
      tail -n 20 "$LOG" >&2
    fi
    rm -rf "$tmp"
  else
    echo "setup: torch-cluster $cluster_version from the cache ($cache)"
  fi
  if ls "$cache"/torch_cluster-"$cluster_version"-*.whl >/dev/null 2>&1; then
    quiet "$PY" -m pip install --no-deps "$cache"/torch_cluster-"$cluster_version"-*.whl
    "$PY" -c 'import torch_cluster' || echo "setup: WARNING: torch_cluster does not import; its backend will be skipped" >&2
  fi
fi
echo "setup: done in $(( (SECONDS - start) / 60 )) min $(( (SECONDS - start) % 60 )) s" \
  "($("$PY" -c 'import gmnn, torch; print("gmnn", gmnn.__version__, "torch", torch.__version__)'); pip's log: $LOG)"
