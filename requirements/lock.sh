#!/usr/bin/env bash
# Regenerate the locks from pyproject.toml's ranges (see requirements/README.md).
#   requirements/lock.sh            keep every locked version the ranges still allow
#   requirements/lock.sh --upgrade  move every package to the newest version the ranges allow
#   requirements/lock.sh --upgrade-package NAME   move one
# Needs uv (./dev.sh installs it from the lock into .venv; ./dev.sh lock runs this with it).
set -euo pipefail
cd "$(dirname "$0")/.."
UV=${UV:-.venv/bin/uv}
common=(--python-version 3.11 --python-platform x86_64-unknown-linux-gnu --generate-hashes
        --no-emit-package scanhead --custom-compile-command "requirements/lock.sh" "$@")
# requirements-runtime.lock: what deploy/install.sh puts on the industrial PC; requirements-dev.lock: that
# plus the tests' and the tools'.
"$UV" pip compile pyproject.toml requirements/build.in --extra genicam -o requirements/requirements-runtime.lock "${common[@]}"
"$UV" pip compile pyproject.toml requirements/build.in requirements/tools.in --extra test --extra genicam \
  -c requirements/requirements-runtime.lock -o requirements/requirements-dev.lock "${common[@]}"
