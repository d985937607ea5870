#!/usr/bin/env bash
# gpmtree: idempotent set-up on a fresh Debian 12 machine, as root.
#  1. Debian packages (compiler, MPI, HDF5) -- only those missing;
#  2. a virtual environment in .venv with the Python dependencies;
#  3. a (non-editable) pip install of the project, redone only when a source file changed.
# Sourced by scripts/run.sh and scripts/test.sh; safe to run again at any time.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${GPMTREE_VENV:-$ROOT/.venv}"
APT_PKGS=(gfortran openmpi-bin libopenmpi-dev libhdf5-dev pkg-config python3-venv python3-dev git)

log() { printf '[bootstrap] %s\n' "$*"; }

missing=()
for p in "${APT_PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ "${#missing[@]}" -gt 0 ]; then
  log "installing Debian packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

PY="${GPMTREE_PYTHON:-python3}"
if [ ! -x "$VENV/bin/python" ]; then
  log "creating virtual environment $VENV"
  "$PY" -m venv "$VENV"
fi
# The source folder gpmtree/ must not shadow the installed build when python runs from the
# repository root (python -m gpmtree): PYTHONSAFEPATH keeps the current directory off sys.path.
grep -q PYTHONSAFEPATH "$VENV/bin/activate" || echo 'export PYTHONSAFEPATH=1' >> "$VENV/bin/activate"
# shellcheck disable=SC1091
source "$VENV/bin/activate"

REQ_STAMP="$VENV/.gpmtree-req"
req_hash=$(sha256sum "$ROOT/requirements.txt" | cut -c1-16)
if [ "$(cat "$REQ_STAMP" 2>/dev/null)" != "$req_hash" ]; then
  log "installing Python dependencies"
  python -m pip install -q --upgrade pip
  python -m pip install -q -r "$ROOT/requirements.txt"
  echo "$req_hash" > "$REQ_STAMP"
fi

BUILD_STAMP="$VENV/.gpmtree-build"
src_hash=$(cd "$ROOT" && git ls-files -co --exclude-standard -- meson.build meson.options pyproject.toml .f2py_f2cmap fortran gpmtree runs \
           | LC_ALL=C sort | xargs -d '\n' sha256sum 2>/dev/null | sha256sum | cut -c1-16)
if [ "$(cat "$BUILD_STAMP" 2>/dev/null)" != "$src_hash" ] || ! python -c "import gpmtree._kernels" 2>/dev/null; then
  log "building and installing gpmtree (meson-python, gfortran, f2py)"
  python -m pip install -q --no-build-isolation --no-deps "$ROOT"
  echo "$src_hash" > "$BUILD_STAMP"
fi
