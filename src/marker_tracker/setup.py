"""colcon (ament_python) build of marker_tracker; executables install to lib/<package>."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "marker_tracker"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["web/*.html"]},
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
    description="Detection, labelling and 2D/3D tracking of the skin markers.",
    license="MIT",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "setup_gui = marker_tracker.commands.setup_gui:main",
            "track = marker_tracker.commands.track:main",
            "tracker = marker_tracker.tracker_node:main",
        ],
    },
)
