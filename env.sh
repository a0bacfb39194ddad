# Enter the pip-only ROS 2 Jazzy environment of this workspace:
#     source env.sh
# (after `make setup`). Activates .venv, puts the venv's ROS prefix and the
# built workspace (install/) on the ament/Python paths, and defines
#     ros2run PACKAGE EXECUTABLE [ARGS...]
# which runs an installed executable the way `ros2 run` does (no ros2 CLI on PyPI).
# On a full Jazzy install use `source install/setup.bash` and `ros2 run` instead.
if [ -n "${BASH_VERSION:-}" ]; then
    _rgbd_root=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
elif [ -n "${ZSH_VERSION:-}" ]; then
    _rgbd_root=$(cd "$(dirname "${(%):-%x}")" && pwd)
else
    _rgbd_root=$(pwd)
fi
if [ ! -x "$_rgbd_root/.venv/bin/python" ] || [ ! -f "$_rgbd_root/install/setup.sh" ]; then
    echo "env.sh: the workspace is not set up yet; run 'make setup' in $_rgbd_root first" >&2
    unset _rgbd_root
    return 1 2>/dev/null || exit 1
fi
RGBD_WORKSPACE=$_rgbd_root
RGBD_VENV=$_rgbd_root/.venv
. "$_rgbd_root/scripts/ros_env.sh"
ros_env_workspace
unset _rgbd_root

ros2run() {
    if [ $# -lt 2 ]; then
        echo "usage: ros2run PACKAGE EXECUTABLE [ARGS...]" >&2
        return 2
    fi
    _exe="$RGBD_WORKSPACE/install/$1/lib/$1/$2"
    if [ ! -x "$_exe" ]; then
        echo "ros2run: no executable '$2' in package '$1' (looked for $_exe)" >&2
        ls "$RGBD_WORKSPACE/install/$1/lib/$1" 2>/dev/null | sed 's/^/  available: /' >&2
        unset _exe
        return 1
    fi
    shift 2
    "$_exe" "$@"
}
