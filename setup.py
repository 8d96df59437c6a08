"""ament_python package aerial_ftc (also installs with pip into a virtual environment)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "aerial_ftc"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/scenarios", glob("config/scenarios/*.yaml")),
        (f"share/{PACKAGE}/config/campaigns", glob("config/campaigns/*.yaml")),
    ],
    install_requires=["setuptools", "numpy", "PyYAML", "matplotlib", "rosbags", "mcap"],
    # the optional independent plant, plant.model: rotorpy (docs/model.md)
    # robustness campaigns, aerial-ftc campaign (docs/campaigns.md)
    extras_require={"rotorpy": ["rotorpy==3.0.0"],
                    "campaign": ["dask==2026.11.0", "distributed==2026.11.0", "pyarrow==26.0.1",
                                 "pandas==3.1.2"]},
    zip_safe=True,
    maintainer="aerial_ftc maintainers",
    maintainer_email="maintainers@aerial-ftc.org",
    description="Observer-based adaptive fault-tolerant flight control (ANFTSM-FTC) "
                "of an aerial robot",
    license="Apache-2.0",
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [
            "aerial-ftc = aerial_ftc.cli:main",
            "sim = aerial_ftc.cli:ros_sim",
            "plant_simulator = aerial_ftc.nodes.plant_simulator:main",
            "fault_observer = aerial_ftc.nodes.fault_observer:main",
            "anftsm_controller = aerial_ftc.nodes.anftsm_controller:main",
            "fault_injector = aerial_ftc.nodes.fault_injector:main",
            "recorder = aerial_ftc.nodes.recorder:main",
            "mocap_bridge = aerial_ftc.nodes.mocap_bridge:main",
            "mocap_simulator = aerial_ftc.nodes.mocap_simulator:main",
            "motor_commands = aerial_ftc.nodes.motor_commands:main",
        ],
    },
)
