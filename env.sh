# Enter the pip-only ROS 2 Jazzy environment of this workspace:
#     source env.sh
# (after `make setup`). Activates .venv, puts the venv's ROS prefix and the
# built workspace (install/) on the ament/Python paths, and, when no real `ros2`
# is on PATH, puts scripts/pip_ros2 there: a `ros2` command with the verbs this
# project's users need (run, launch, bag, topic, node, service; PyPI has no ros2cli).
# On a full Jazzy install use `source install/setup.bash` and the real `ros2`.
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
if ! command -v ros2 >/dev/null 2>&1 || [ "$(command -v ros2)" = "$_rgbd_root/scripts/pip_ros2/ros2" ]; then
    case ":$PATH:" in
        *":$_rgbd_root/scripts/pip_ros2:"*) ;;
        *) PATH="$_rgbd_root/scripts/pip_ros2:$PATH" ;;
    esac
    export PATH
fi
RGBD_VENV=$_rgbd_root/.venv
. "$_rgbd_root/scripts/ros_env.sh"
ros_env_workspace
unset _rgbd_root
