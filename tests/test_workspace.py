"""The workspace's shape: manifests, dependencies, executables, layout rules.

These checks keep the packages installable on a full Jazzy install (rosdep,
colcon, ros2 run) while they are only ever built here from PyPI wheels.
"""

import ast
import configparser
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from catkin_pkg.package import parse_package

WORKSPACE = Path(__file__).resolve().parents[1]
SRC = WORKSPACE / "src"
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / "package.xml").exists())
PYTHON_PACKAGES = [p for p in PACKAGES if (SRC / p / "setup.py").exists()]
DESIGN_PACKAGES = {"rgbd_msgs", "rgbd_camera", "marker_tracker", "biomech_pipeline", "rgbd_bringup"}

# Top-level Python module -> rosdep key that provides it (Ubuntu 24.04 / rosdistro).
# A module missing here fails the dependency test: add it here and to package.xml.
MODULE_KEYS = {
    "rclpy": "rclpy",
    "ament_index_python": "ament_index_python",
    "rgbd_msgs": "rgbd_msgs",
    "rgbd_camera": "rgbd_camera",
    "marker_tracker": "marker_tracker",
    "biomech_pipeline": "biomech_pipeline",
    "rgbd_bringup": "rgbd_bringup",
    "builtin_interfaces": "builtin_interfaces",
    "std_msgs": "std_msgs",
    "sensor_msgs": "sensor_msgs",
    "geometry_msgs": "geometry_msgs",
    "rcl_interfaces": "rcl_interfaces",
    "launch": "launch",
    "launch_ros": "launch_ros",
    "rosgraph_msgs": "rosgraph_msgs",
    "diagnostic_msgs": "diagnostic_msgs",
    "tf2_msgs": "tf2_msgs",
    "pyrealsense2": "python3-pyrealsense2-pip",
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "cv2": "python3-opencv",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
    "rosbags": "python3-rosbags-pip",
    "biorbd": "python3-biorbd-pip",
    "biobuddy": "python3-biobuddy-pip",
    "daqp": "python3-daqp-pip",
    "osqp": "python3-osqp-pip",
    "ezc3d": "python3-ezc3d-pip",
    "foxglove": "python3-foxglove-sdk-pip",
    "websockets": "python3-websockets-pip",
    "google": "python3-protobuf-pip",  # google.protobuf
}
# Imported by an offline tool only, never by a node, and so a test dependency (the
# tool says how to install it): opensim checks .osim conversions (biomech_pipeline.osim).
OPTIONAL_KEYS = {"opensim": "python3-opensim-pip"}
# Keys of the public rosdep database this workspace uses; others must be in rosdep.yaml.
PUBLIC_KEYS = {
    "python3-numpy",
    "python3-scipy",
    "python3-opencv",
    "python3-yaml",
    "python3-matplotlib",
    "python3-tqdm",
    "python3-pytest",
}
# Allowed package-to-package dependencies (ARCHITECTURE.md §2).
ALLOWED_INTERNAL = {
    "rgbd_msgs": set(),
    "rgbd_camera": {"rgbd_msgs"},
    "marker_tracker": {"rgbd_msgs", "rgbd_camera"},
    "biomech_pipeline": {"rgbd_msgs", "rgbd_camera", "marker_tracker"},
    "rgbd_bringup": {"rgbd_msgs", "rgbd_camera", "marker_tracker", "biomech_pipeline"},
}


def python_sources(package):
    """Runtime modules of an ament_python package (its tests excluded)."""
    return sorted((SRC / package / package).rglob("*.py"))


def imported_modules(path):
    """Top-level names of every import in a file, including importlib.import_module('x')."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def declared(package, kinds=("exec_depends", "build_export_depends")):
    manifest = parse_package(SRC / package)
    return {d.name for kind in kinds for d in getattr(manifest, kind)}


def console_scripts(package):
    """(executable, module, function) from setup.py's entry points."""
    text = (SRC / package / "setup.py").read_text(encoding="utf-8")
    return re.findall(r'"([\w-]+) = ([\w.]+):(\w+)"', text)


def test_the_design_packages_exist():
    assert set(PACKAGES) == DESIGN_PACKAGES


@pytest.mark.parametrize("package", PACKAGES)
def test_manifest_validates(package):
    warnings = []
    manifest = parse_package(SRC / package, warnings=warnings)
    assert warnings == []
    assert manifest.package_format == 3
    assert manifest.name == package
    build_type = manifest.get_build_type()
    assert build_type == ("ament_cmake" if package == "rgbd_msgs" else "ament_python")
    assert manifest.licenses == ["MIT"]


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_every_import_is_a_declared_dependency(package):
    needed, optional = set(), set()
    for path in python_sources(package):
        for module in imported_modules(path):
            if module in sys.stdlib_module_names or module == package:
                continue
            if module in OPTIONAL_KEYS:
                optional.add(OPTIONAL_KEYS[module])
                continue
            assert module in MODULE_KEYS, f"{path}: import {module} has no rosdep key"
            needed.add(MODULE_KEYS[module])
    missing = needed - declared(package)
    assert not missing, f"{package}/package.xml lacks <exec_depend> for {sorted(missing)}"
    missing = optional - declared(package, ("test_depends", "exec_depends"))
    assert not missing, f"{package}/package.xml lacks <test_depend> for {sorted(missing)}"


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_message_packages_loaded_by_name_are_declared(package):
    """conversions.py imports message modules from type-name strings."""
    needed = set()
    for path in python_sources(package):
        needed.update(
            re.findall(r'"(\w+_msgs|builtin_interfaces)/msg/\w+"', path.read_text(encoding="utf-8"))
        )
    # the RealSense SDK's ROS 1 StreamInfo exists only in the rosbags typestore of its file format
    assert needed - {"realsense_msgs"} <= declared(package)


@pytest.mark.parametrize("package", PACKAGES)
def test_dependency_direction(package):
    internal = declared(package, ("build_depends", "exec_depends", "build_export_depends"))
    assert internal & DESIGN_PACKAGES <= ALLOWED_INTERNAL[package]


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_every_package_a_package_starts_is_a_dependency(package):
    """The nodes a package's bring-up and launch files start (NodeSpec("pkg", ...),
    Node(package="pkg", ...)) come from packages its package.xml declares (exec_depend)."""
    sources = [*python_sources(package), *sorted((SRC / package / "launch").glob("*.py"))]
    started = set()
    for path in sources:
        text = path.read_text(encoding="utf-8")
        started |= set(re.findall(r'NodeSpec\(\s*"(\w+)"', text))
        started |= set(re.findall(r'package=["\'](\w+)["\']', text))
    missing = started - {package} - declared(package)
    assert not missing, f"{package} starts nodes of {sorted(missing)} without depending on them"


def test_non_public_rosdep_keys_are_defined_in_rosdep_yaml():
    custom = yaml.safe_load((WORKSPACE / "rosdep.yaml").read_text(encoding="utf-8"))
    for package in PACKAGES:
        manifest = parse_package(SRC / package)
        for dep in manifest.exec_depends + manifest.test_depends + manifest.build_depends:
            if dep.name.startswith("python3-") and dep.name not in PUBLIC_KEYS:
                assert dep.name in custom, f"{package}: rosdep key {dep.name} is defined nowhere"
                assert custom[dep.name]["ubuntu"]["pip"]["packages"]


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_setup_cfg_installs_executables_where_ros2_run_looks(package):
    config = configparser.ConfigParser()
    config.read(SRC / package / "setup.cfg")
    assert config["develop"]["script_dir"] == f"$base/lib/{package}"
    assert config["install"]["install_scripts"] == f"$base/lib/{package}"
    assert (SRC / package / "resource" / package).exists()


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_cores_are_ros_free(package):
    """Only node modules (`*_node.py`) may import rclpy; everything else runs without ROS."""
    for path in python_sources(package):
        if path.name.endswith("_node.py"):
            continue
        assert "rclpy" not in imported_modules(path), f"{path} imports rclpy outside a node"


EXECUTABLES = [(p, *entry) for p in PYTHON_PACKAGES for entry in console_scripts(p)]


@pytest.mark.parametrize(("package", "executable", "module", "function"), EXECUTABLES)
def test_executable_runs_both_ways(package, executable, module, function):
    """`ros2 run`'s file in install/<pkg>/lib/<pkg> and `python -m` both start it."""
    installed = WORKSPACE / "install" / package / "lib" / package / executable
    assert installed.exists(), f"{installed} missing: rebuild (make setup)"
    for command in ([str(installed), "--help"], [sys.executable, "-m", module, "--help"]):
        result = subprocess.run(command, capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
        assert "usage:" in result.stdout


# The one command-line module outside commands/: the pip-only `ros2` verbs (scripts/pip_ros2).
CLI_OUTSIDE_COMMANDS = {"rgbd_camera.ros2_cli"}


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_command_lines_live_in_commands(package):
    """The core/CLI split shows in the tree: an executable is a node (`*_node`) or a module
    of `<package>.commands`, and a module with an argument parser and `main` is one of
    those; no core or node module imports from `commands`."""
    for executable, module, _ in console_scripts(package):
        assert module.endswith("_node") or module.startswith(f"{package}.commands."), (
            f"{executable} = {module}: put the command line into {package}/commands/"
        )
    for path in python_sources(package):
        module = ".".join(path.relative_to(SRC / package).with_suffix("").parts)
        text = path.read_text(encoding="utf-8")
        in_commands = f"{package}.commands." in module + "."
        is_cli = "argparse.ArgumentParser(" in text and "\ndef main(" in text
        if is_cli and not module.endswith("_node") and module not in CLI_OUTSIDE_COMMANDS:
            assert in_commands, f"{module} parses a command line: move it to {package}/commands/"
        if not in_commands:
            assert ".commands" not in " ".join(
                sorted(n for n in _imported_names(path) if n.startswith(package))
            ), f"{module} imports a command module"


def _imported_names(path):
    """Full module names of every `import x.y` / `from x.y import` in a file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def test_colcon_meta_names_existing_packages():
    meta = json.loads((WORKSPACE / "colcon.meta").read_text(encoding="utf-8"))
    assert set(meta["names"]) <= set(PACKAGES)


def test_generated_folders_are_ignored():
    ignored = (WORKSPACE / ".gitignore").read_text(encoding="utf-8").split()
    for folder in (".venv/", "build/", "install/", "log/", "out/"):
        assert folder in ignored


def test_readme_starts_with_the_two_commands():
    readme = (WORKSPACE / "README.md").read_text(encoding="utf-8")
    first_block = readme.split("```")[1]
    assert "make demo" in first_block and "make test" in first_block


def test_ros_traffic_stays_on_loopback_in_this_run():
    assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
    assert 0 < int(os.environ["ROS_DOMAIN_ID"]) <= 101


def test_a_claimed_ros_domain_is_nobody_elses():
    """A domain held by one test (or another run: the lock is per file, across processes)
    is not handed out again until released."""
    import subprocess
    import sys

    from conftest import TESTS_DIR, claim_domain

    first, fd = claim_domain(42)
    try:
        second, other = claim_domain(first - 1)  # starts at `first`: must skip it
        os.close(other)
        assert second != first and 1 <= second <= 100
        probe = (
            "import sys; sys.path.insert(0, sys.argv[1]); from conftest import claim_domain;"
            " print(claim_domain(int(sys.argv[2]))[0])"
        )
        another_run = subprocess.run(
            [sys.executable, "-c", probe, str(TESTS_DIR), str(first - 1)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert int(another_run.stdout) != first, another_run.stderr
    finally:
        os.close(fd)
    again, fd = claim_domain(first - 1)
    os.close(fd)
    assert again == first


LAUNCH_FILES = sorted(SRC.glob("*/launch/*.launch.py"))
# the graphs' launch files build their nodes from rgbd_bringup.graph (checked in its tests)
NODE_LAUNCH_FILES = [p for p in LAUNCH_FILES if p.parts[-3] != "rgbd_bringup"]


def test_the_graph_launch_files_are_the_ones_the_pip_only_ros2_runs():
    from rgbd_bringup.graph import COMMON_LAUNCH_ARGUMENTS
    from rgbd_camera.ros2_cli import GRAPHS, NODES

    graphs = {(p.parts[-3], p.name) for p in LAUNCH_FILES if p not in NODE_LAUNCH_FILES}
    assert graphs == set(GRAPHS)
    assert {(p.parts[-3], p.name) for p in NODE_LAUNCH_FILES} == set(NODES)
    for package, file in GRAPHS:
        text = (SRC / package / "launch" / file).read_text(encoding="utf-8")
        ast.parse(text)
        declared_arguments = set(re.findall(r'DeclareLaunchArgument\(\s*"(\w+)"', text))
        if "graph.COMMON_LAUNCH_ARGUMENTS" in text:
            declared_arguments |= {name for name, _, _ in COMMON_LAUNCH_ARGUMENTS}
        assert declared_arguments == set(GRAPHS[(package, file)][1]), file


@pytest.mark.parametrize("path", NODE_LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_files_start_existing_executables_with_shipped_parameters(path):
    """Launch files (full Jazzy only) name executables and parameter files that exist."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    named = [
        {k.arg: getattr(k.value, "value", None) for k in call.keywords}
        for call in ast.walk(tree)
        if isinstance(call, ast.Call) and getattr(call.func, "id", "") == "Node"
    ]
    nodes = [(n.get("package"), n.get("executable")) for n in named]
    assert nodes and all(None not in n for n in nodes), f"{path} starts no node by name"
    for package, executable in nodes:
        assert executable in {e for e, _, _ in console_scripts(package)}, (package, executable)
        params = SRC / package / "config" / f"{executable}_params.yaml"
        assert params.exists(), params
        content = yaml.safe_load(params.read_text(encoding="utf-8"))
        assert list(content) == [executable] and "ros__parameters" in content[executable]


def test_launch_files_run_under_ros2_launch():
    pytest.importorskip("launch_ros", reason="needs a full Jazzy install for `ros2 launch`")
    for path in LAUNCH_FILES:
        namespace: dict = {}
        exec(compile(path.read_text(encoding="utf-8"), str(path), "exec"), namespace)
        assert namespace["generate_launch_description"]() is not None
