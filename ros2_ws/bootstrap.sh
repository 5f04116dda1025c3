#!/usr/bin/env bash
# One idempotent set-up of the RISoUAV workspace on a fresh Debian 12 / CPython 3.11 machine:
# venv with the pinned wheels, the CMake path fix-up, colcon build. A second run with nothing
# changed only re-checks stamps and lets colcon skip unchanged packages.
set -euo pipefail

WS="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$WS/.." && pwd)"
VENV="$WS/venv"
REQ="$WS/requirements.txt"
STEP="start"
DEPS_ONLY=0
[ "${1:-}" = "--deps-only" ] && DEPS_ONLY=1  # venv only, no colcon build (container layers)

fail() {
    echo "bootstrap: FAILED at step '$STEP' (see the output above)" >&2
    exit 1
}
trap fail ERR

say() { echo "bootstrap: $*"; }

# One bootstrap at a time per workspace (parallel make targets, helpers, CI).
exec 9>"$WS/.bootstrap.lock"
flock 9

STEP="check system tools"
missing=()
for tool in cmake make gcc g++; do
    command -v "$tool" >/dev/null 2>&1 || missing+=("$tool")
done
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        say "installing ${missing[*]} from Debian"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
            cmake make gcc g++ >/dev/null
    else
        echo "bootstrap: missing system tools: ${missing[*]} (install cmake, make, gcc, g++)" >&2
        false
    fi
fi

STEP="find CPython 3.11"
PY="${RISOUAV_PYTHON:-}"
if [ -z "$PY" ]; then
    for cand in python3.11 python3; do
        if command -v "$cand" >/dev/null 2>&1 && \
           "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
            PY="$(command -v "$cand")"
            break
        fi
    done
fi
if [ -z "$PY" ]; then
    echo "bootstrap: CPython 3.11 is required (the ROS 2 Jazzy wheels are cp311)" >&2
    false
fi

STEP="check Python headers"
if ! "$PY" -c 'import os, sys, sysconfig; \
sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))'; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        say "installing python3-dev and python3-venv from Debian (Python.h is needed to build)"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
            python3-dev python3-venv >/dev/null
    else
        echo "bootstrap: Python.h not found: install the python3-dev package" >&2
        false
    fi
fi

STEP="create virtual environment"
if [ ! -x "$VENV/bin/python" ]; then
    say "creating $VENV"
    "$PY" -m venv "$VENV" || {
        if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
            apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
            "$PY" -m venv "$VENV"
        else
            false
        fi
    }
fi

STEP="install pinned requirements"
stamp="$VENV/.requirements.sha256"
want="$(sha256sum "$REQ" | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
    say "installing pinned requirements (first run takes about half a minute)"
    # uv (pinned in the requirements) installs the same pins as pip in a fifth of the time:
    # parallel downloads and bytecode compiles. Copies, not hardlinks, since fixup_cmake.py
    # rewrites files in the venv, which must not reach uv's cache. pip when uv cannot install.
    uv_pin="$(grep -E '^uv==' "$REQ")"
    if [ -z "${SSL_CERT_FILE:-}" ] && [ -n "${PIP_CERT:-}" ]; then
        export SSL_CERT_FILE="$PIP_CERT"  # uv's CA bundle behind a TLS-intercepting proxy
    fi
    if "$VENV/bin/python" -m pip install -q --disable-pip-version-check "$uv_pin"; then
        "$VENV/bin/uv" pip install -q --python "$VENV/bin/python" --link-mode copy \
            --compile-bytecode ${PIP_FIND_LINKS:+--find-links "$PIP_FIND_LINKS"} -r "$REQ"
    else
        say "uv ($uv_pin) did not install: installing with pip (about two minutes)"
        "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$REQ"
    fi
    echo "$want" > "$stamp"
    rm -f "$VENV/.cmake-fixup"
fi

STEP="fix CMake paths of the manylinux wheels"
if [ ! -f "$VENV/.cmake-fixup" ]; then
    "$VENV/bin/python" "$WS/fixup_cmake.py" "$VENV"
    touch "$VENV/.cmake-fixup"
fi

if [ "$DEPS_ONLY" = 1 ]; then
    say "dependencies ready (--deps-only: no build)"
    exit 0
fi

STEP="colcon build"
# shellcheck source=/dev/null
source "$WS/env.sh"
cd "$ROOT"
export COLCON_LOG_PATH="$WS/log"
mkdir -p "$WS/log"
"$VENV/bin/colcon" build \
    --base-paths "$ROOT/src" \
    --build-base "$WS/build" \
    --install-base "$WS/install" \
    --symlink-install --merge-install \
    --event-handlers console_cohesion- status- summary+ \
    --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
    -DRISOUAV_PYTHON_ONLY=ON \
    > "$WS/log/last_build.txt" 2>&1 || { tail -40 "$WS/log/last_build.txt"; false; }
tail -1 "$WS/log/last_build.txt"

STEP="check the environment"
source "$WS/env.sh"
"$VENV/bin/python" -c "import rclpy, risouav_msgs.msg, foxglove_msgs.msg, risouav_planner, \
risouav_beamformer, risouav_bridge" || false
say "ready; run 'source ros2_ws/env.sh' to use the workspace in a shell"
