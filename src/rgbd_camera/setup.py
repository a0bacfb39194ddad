"""colcon (ament_python) build of rgbd_camera; executables install to lib/<package>."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rgbd_camera"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.json")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="RGBD upper-limb maintainers",
    maintainer_email="maintainers@rgbd-upper-limb.invalid",
    description="Camera sources, session player/recorder, shared message helpers.",
    license="MIT",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "bag_info = rgbd_camera.commands.bag_info:main",
            "folder_recording = rgbd_camera.commands.folder_recording:main",
            "player = rgbd_camera.player_node:main",
            "camera = rgbd_camera.camera_node:main",
            "recorder = rgbd_camera.recorder_node:main",
        ],
    },
)
