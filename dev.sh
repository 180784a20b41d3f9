#!/usr/bin/env bash
# Set up the environment (a local .venv, exactly the versions in requirements/requirements-dev.lock) and run the product.
#   ./dev.sh demo [args]          a complete simulated scan, end to end, through the real protocol stacks
#   ./dev.sh test [pytest args]   the test suite
#   ./dev.sh test --latest|--oldest [pytest args]
#                                 the suite in .venv-latest / .venv-oldest, on the newest (oldest) versions
#                                 pyproject.toml's ranges allow today: a breaking release shows here before
#                                 the lock is moved (requirements/README.md)
#   ./dev.sh lock [--upgrade]     regenerate the locks from pyproject.toml's ranges
# Needs only Python 3.11 and access to PyPI.
set -euo pipefail
cd "$(dirname "$0")"

PY=${PYTHON:-}
if [ -z "$PY" ]; then
  for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      PY=$cand; break
    fi
  done
fi
[ -n "$PY" ] || { echo "dev.sh: Python 3.11 is required (set PYTHON=/path/to/python3.11)" >&2; exit 2; }

# venv DIR LOCK: (re)create DIR with exactly LOCK's packages (hash-checked, nothing resolved), then the
# project itself, editable and without build isolation (its build backend is in the lock too).
venv() {
  local dir=$1 lock stamp
  lock=$(genicam_lock "$2")
  stamp=$dir/.installed-$(cat "$lock" pyproject.toml | sha1sum | cut -c1-12)
  [ -f "$stamp" ] && return
  rm -rf "$dir"
  "$PY" -m venv "$dir"
  "$dir/bin/python" -m pip install --quiet --no-deps --require-hashes -r "$lock"
  "$dir/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e .
  touch "$stamp"
}

# genicam_lock LOCK: LOCK, or a copy without the genicam extra (PyGObject, pycairo) where PyGObject cannot be
# built (Debian's GObject-introspection and cairo headers missing): everything else installs, the sim's
# GenICam camera falls back to the in-process twin and the camera tests skip, each saying why (docs/cameras.md).
genicam_lock() {
  if pkg-config --exists gobject-introspection-1.0 cairo 2>/dev/null; then echo "$1"; return; fi
  echo "dev.sh: GenICam cameras off (PyGObject cannot be built here); to have them:" \
       "apt-get install libgirepository1.0-dev libcairo2-dev pkg-config gir1.2-aravis-0.8 aravis-tools" >&2
  local out=.venv-$(basename "${1%.lock}")-without-genicam.lock  # untracked (.gitignore)
  awk '/^(pygobject|pycairo)==/ {skip = 1; next} skip && /^    / {next} {skip = 0; print}' "$1" > "$out"
  echo "$out"
}

# A lock resolved today at one end of the ranges, into a scratch file (the tracked locks are not touched).
lane_lock() {
  local out=.venv-$1.lock resolution=$2
  .venv/bin/uv pip compile pyproject.toml requirements/build.in requirements/tools.in --extra test --extra genicam --quiet --generate-hashes \
    --no-emit-package scanhead --python-version 3.11 --resolution "$resolution" -o "$out"
  echo "$out"
}

venv .venv requirements/requirements-dev.lock
cmd=${1:-}; shift || true
case "$cmd" in
  demo) exec .venv/bin/scanhead scan --sim --out out/demo "$@" ;;
  test)
    case "${1:-}" in
      --latest|--oldest)
        lane=${1#--}; shift
        lock=$(lane_lock "$lane" "$([ "$lane" = latest ] && echo highest || echo lowest-direct)")
        venv ".venv-$lane" "$lock"
        echo "dev.sh: $lane lane:" $(grep -E '^(pymodbus|canopen|python-can|numpy|opencv[a-z-]*)==' "$lock" | cut -d' ' -f1)
        exec ".venv-$lane/bin/python" -m pytest "$@" ;;
    esac
    exec .venv/bin/python -m pytest "$@" ;;
  lock) exec requirements/lock.sh "$@" ;;
  *) echo "usage: ./dev.sh demo|test|lock [args]" >&2; exit 2 ;;
esac
