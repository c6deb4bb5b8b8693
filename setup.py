"""maskmvs_ros: an ament_python package that also installs with plain pip.

Exact dependency pins live in requirements.txt (the one place); here the
runtime dependencies are named without versions so that a ROS workspace can
satisfy them from its own packages.
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "maskmvs_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*", "msg_adapters"]),
    package_data={f"{PACKAGE}.weights": ["*.safetensors"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", ["config/maskmvs.yaml"]),  # node parameters; recipes stay in the repo
        (f"share/{PACKAGE}/config/planes", glob("config/planes/*.yaml")),
        (f"share/{PACKAGE}/config", glob("config/*.xml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    install_requires=[
        "numpy",
        "opencv-python-headless",
        "PyYAML",
        "safetensors",
        "torch",
        "mcap",
        "rosbags",
        "tqdm",
        "matplotlib",
        "ray",
    ],
    zip_safe=False,
    python_requires=">=3.10",
    description="Live multi-view metric depth (MaskMVS) for ROS 2",
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "maskmvs = maskmvs_ros.cli.main:main_exit",
            "maskmvs_node = maskmvs_ros.node:main",
        ],
    },
)
