"""colcon (ament_python) build of rgbd_bringup; executables install to lib/<package>."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rgbd_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.xml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="RGBD upper-limb maintainers",
    maintainer_email="maintainers@rgbd-upper-limb.invalid",
    description="The node graph defined once: bring-up, launch files, Fast DDS profiles.",
    license="MIT",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "bringup = rgbd_bringup.commands.bringup:main",
        ],
    },
)
