# Shell environment for the pip-only ROS 2 Jazzy: the venv is itself an ament
# prefix (share/, lib/, include/). Sourced by env.sh and the scripts; uses
# RGBD_WORKSPACE and RGBD_VENV, or derives them from this file's location.
#   ros_env_workspace      also source the built workspace (install/)
#   ros_env_isolate        loopback discovery + a random ROS_DOMAIN_ID (tests, demo, benchmarks)
RGBD_WORKSPACE=${RGBD_WORKSPACE:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)}
RGBD_VENV=${RGBD_VENV:-$RGBD_WORKSPACE/.venv}
export RGBD_WORKSPACE RGBD_VENV
# shellcheck source=/dev/null
. "$RGBD_VENV/bin/activate"
case ":${AMENT_PREFIX_PATH:-}:" in *":$RGBD_VENV:"*) ;; *) export AMENT_PREFIX_PATH="$RGBD_VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;; esac
case ":${CMAKE_PREFIX_PATH:-}:" in *":$RGBD_VENV:"*) ;; *) export CMAKE_PREFIX_PATH="$RGBD_VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}" ;; esac
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}

ros_env_workspace() {
    # colcon's generic POSIX setup script; it reads unset variables, so no `set -u` inside
    case $- in *u*) _rgbd_nounset=1; set +u ;; *) _rgbd_nounset= ;; esac
    # shellcheck source=/dev/null
    COLCON_CURRENT_PREFIX="$RGBD_WORKSPACE/install" . "$RGBD_WORKSPACE/install/setup.sh"
    if [ -n "$_rgbd_nounset" ]; then set -u; fi
    unset _rgbd_nounset
}

ros_env_isolate() {
    export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    ROS_DOMAIN_ID=$(shuf -i 1-100 -n 1)
    export ROS_DOMAIN_ID
}
