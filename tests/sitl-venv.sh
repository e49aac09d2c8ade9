#!/usr/bin/env bash
# Builds (once) the small Python venv of the SITL tests: pymavlink, which tests/sitl/vehicle_stub.py
# speaks MAVLink 2 with as a PX4-like vehicle, and pytest for tests/sitl/test_stub.py; prints the
# venv's python on its last stdout line. It lives in ~/.cache/rally-sitl-venv (RALLY_SITL_VENV
# overrides) with a stamp file holding the pinned requirements, so a changed pin rebuilds it; a
# cached venv answers in well under a second (all wheels: under a minute to build from PyPI).
set -euo pipefail

# pymavlink 2.4.50 needs lxml and fastcrc (its Requires-Dist); pytest's own deps are pinned too so
# a rebuild resolves the same set.
REQUIREMENTS="pymavlink==2.4.50 lxml==6.2.1 fastcrc==0.5.0"
REQUIREMENTS+=" pytest==9.2.0 iniconfig==2.3.1 packaging==26.4 pluggy==1.7.0 Pygments==2.21.0"
PYTHON="${PYTHON:-python3}"
PY_TAG="$("$PYTHON" -c 'import sys; print(f"py{sys.version_info[0]}{sys.version_info[1]}")')"
VENV="${RALLY_SITL_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/rally-sitl-venv}"
STAMP="$VENV/.ready"
WANT="$PY_TAG $REQUIREMENTS"

if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$WANT" ]; then
    echo "tests/sitl-venv.sh: building the SITL venv in $VENV" >&2
    rm -rf "$VENV"
    mkdir -p "$(dirname "$VENV")"
    "$PYTHON" -m venv "$VENV"
    # shellcheck disable=SC2086  # the requirements are one word each
    "$VENV/bin/pip" install --quiet --disable-pip-version-check --no-deps $REQUIREMENTS >&2
    "$VENV/bin/python" -c 'import pymavlink.mavutil, pytest' >&2
    echo "$WANT" >"$STAMP"
fi
echo "$VENV/bin/python"
