#!/usr/bin/env bash
# Set up the pip-only ROS 2 Jazzy workspace: system packages, .venv, CMake path
# fix, colcon build. Idempotent: every step is skipped when its inputs did not
# change, so a re-run with nothing to do takes a few seconds.
#
# Environment knobs:
#   PYTHON=python3.12   interpreter for the venv (3.11 or 3.12; default: first found)
#   VENV=.venv          where the venv lives
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${VENV:-$ROOT/.venv}
cd "$ROOT"

step() { printf '\033[1m[setup]\033[0m %s\n' "$*"; }
fail() {
    printf '\033[31m[setup] FAILED:\033[0m %s\n' "$*" >&2
    exit 1
}
trap 'fail "command on line $LINENO exited with status $? (see the output above)"' ERR

# ---------------------------------------------------------------- interpreter
supported() { "$1" -c 'import sys; sys.exit(sys.version_info[:2] not in ((3, 11), (3, 12)))' 2>/dev/null; }
pick_python() {
    if [[ -n "${PYTHON:-}" ]]; then
        supported "$PYTHON" ||
            fail "PYTHON=$PYTHON does not run as Python 3.11 or 3.12 (the ROS 2 Jazzy wheels exist for these two only)"
        command -v "$PYTHON"
        return
    fi
    for candidate in python3.11 python3.12 python3; do
        if supported "$candidate"; then
            command -v "$candidate"
            return
        fi
    done
    fail "no working Python 3.11 or 3.12 on PATH (the ROS 2 Jazzy wheels exist for these two only); set PYTHON=..."
}
PY=$(pick_python) || exit 1
PY_VERSION=$("$PY" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')

# ------------------------------------------------------------ system packages
# libusb for pyrealsense2, a C/C++ compiler for the rosidl typesupport of rgbd_msgs,
# Debian's chromium for the set-up page tests (Playwright drives it; no browser download).
missing=()
dpkg-query -W -f='${Status}' libusb-1.0-0 2>/dev/null | grep -q 'ok installed' || missing+=(libusb-1.0-0)
command -v chromium >/dev/null || missing+=(chromium)
command -v g++ >/dev/null || missing+=(g++)
command -v make >/dev/null || missing+=(make)
if ((${#missing[@]})); then
    step "installing system packages: ${missing[*]}"
    command -v apt-get >/dev/null || fail "missing ${missing[*]} and no apt-get to install them"
    SUDO=""
    [[ $(id -u) -eq 0 ]] || SUDO=sudo
    $SUDO apt-get update -qq || fail "apt-get update failed"
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" ||
        fail "apt-get install ${missing[*]} failed"
fi

# ----------------------------------------------------------------------- venv
if [[ -x "$VENV/bin/python" ]] &&
    [[ $("$VENV/bin/python" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")') != "$PY_VERSION" ]]; then
    step "the venv at $VENV uses another Python than $PY_VERSION: recreating it"
    rm -rf "$VENV"
fi
if [[ ! -x "$VENV/bin/python" ]]; then
    step "creating $VENV with $PY (Python $PY_VERSION)"
    "$PY" -m venv "$VENV" || fail "could not create the venv (is the python3-venv package installed?)"
fi

req_hash=$(cat requirements/requirements.txt requirements/constraints.txt | sha256sum | cut -c1-16)
req_stamp="$VENV/.requirements-$req_hash"
if [[ ! -f "$req_stamp" ]]; then
    step "installing Python packages (pinned in requirements/constraints.txt)"
    export PIP_DISABLE_PIP_VERSION_CHECK=1
    pip_log=$(mktemp)
    pip_status=0
    "$VENV/bin/python" -m pip install --quiet -r requirements/requirements.txt \
        -c requirements/constraints.txt >"$pip_log" 2>&1 || pip_status=$?
    # drop pip's notes about configured package indexes that do not exist on this machine
    grep -v '^WARNING: Location .* is ignored' "$pip_log" || true
    rm -f "$pip_log"
    ((pip_status == 0)) || fail "pip install failed (exit $pip_status): see its output above"
    rm -f "$VENV"/.requirements-*
    touch "$req_stamp"
fi

# ROS 2 wheels hard-code their build machine's Python paths in exported CMake files.
"$VENV/bin/python" scripts/fix_ros_cmake_paths.py "$VENV"

# ---------------------------------------------------------------- colcon build
build_stamp=install/.build-stamp
if [[ ! -f "$build_stamp" ]] ||
    [[ -n $(find src colcon.meta requirements "$req_stamp" -newer "$build_stamp" -print -quit) ]]; then
    step "colcon build"
    # shellcheck source=/dev/null
    RGBD_WORKSPACE=$ROOT RGBD_VENV=$VENV source "$ROOT/scripts/ros_env.sh"
    colcon --log-base log build --base-paths src --build-base build --install-base install \
        --symlink-install --event-handlers console_cohesion- summary+ \
        --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" ||
        fail "colcon build failed: see the output above and log/latest_build/"
    touch "$build_stamp"
fi
step "ready: source ./env.sh to enter the environment"
