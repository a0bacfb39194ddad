#!/usr/bin/env bash
# Lint and run every test of the workspace (called by `make test` after setup).
#   1. ruff check + ruff format --check        (fails on any finding)
#   2. pytest over tests/ (workspace-level: multi-process ROS, bags, layout)
#   3. colcon test over src/* (each package's own tests), with
#      --return-code-on-test-failure
# Every ROS process started by a test stays on loopback:
# ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a random ROS_DOMAIN_ID for the run.
# Option: --lint-only. Extra pytest arguments: PYTEST_ARGS="-k conversions".
set -uo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
# shellcheck source=/dev/null
source scripts/ros_env.sh
ros_env_workspace
ros_env_isolate

export ROS_PYTHON_CHECK_FIELDS=1
export PYTHONDONTWRITEBYTECODE=1
say() { printf '\033[1m[test]\033[0m %s\n' "$*"; }

status=0
say "ruff check"
ruff check . || status=1
say "ruff format --check"
ruff format --check . || status=1
if [[ "${1:-}" == "--lint-only" ]]; then
    exit $status
fi

say "pytest tests/ (ROS_DOMAIN_ID=$ROS_DOMAIN_ID, discovery LOCALHOST)"
results=build/workspace_tests
mkdir -p "$results"
rm -f build/*/pytest.xml
# shellcheck disable=SC2086
python -m pytest tests ${PYTEST_ARGS:-} --junit-xml="$results/pytest.xml"
rc=$?
if [[ $rc -eq 5 ]]; then
    echo "[test] pytest collected no tests in tests/: the test command must run tests" >&2
    status=1
elif [[ $rc -ne 0 ]]; then
    status=1
fi

say "colcon test (package tests)"
colcon --log-base log test --base-paths src --build-base build --install-base install \
    --event-handlers console_direct+ --return-code-on-test-failure \
    ${PYTEST_ARGS:+--pytest-args $PYTEST_ARGS} || status=1
colcon test-result --test-result-base build --verbose >/dev/null || true

python scripts/summarize_test_results.py build
exit $status
