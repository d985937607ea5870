#!/usr/bin/env bash
# Set up everything that is missing (Debian packages, .venv, build), then run the test suite
# against the installed build.  Extra arguments go to pytest (e.g. -m "not slow", -k sod).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
export PYTHONSAFEPATH=1                    # test the installed package, not the source folder
export OMP_NUM_THREADS=1
# two workers (pytest-xdist), each test file on one worker so that its module fixtures run once
exec pytest -p no:cacheprovider -n 2 --dist loadfile "$@" tests
