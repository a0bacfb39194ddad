"""colcon (ament_python) build of biomech_pipeline; executables install to lib/<package>."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "biomech_pipeline"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["default_scaling.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.json")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="RGBD upper-limb maintainers",
    maintainer_email="maintainers@rgbd-upper-limb.invalid",
    description="Upper-limb musculoskeletal pipeline: IK, ID, EMG, static optimization.",
    license="MIT",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "analyze = biomech_pipeline.commands.analyze:main",
            "simulate = biomech_pipeline.commands.simulate:main",
            "biomech = biomech_pipeline.biomech_node:main",
            "emg = biomech_pipeline.emg_node:main",
            "viewer = biomech_pipeline.viewer_node:main",
            "scale = biomech_pipeline.commands.scale:main",
            "validate = biomech_pipeline.commands.validate:main",
        ],
    },
)
