"""sling_ros: one ament_python package that also installs with plain pip.

Dependencies are pinned here and nowhere else; the version is package.xml's; the
node list (sling_ros/nodes.py) gives the node packages and their executables.
"""
import re
import sys
from pathlib import Path

from setuptools import find_packages, setup

ROOT = Path(__file__).parent
sys.path.insert(0, str(ROOT))
from sling_ros.nodes import NODES, PACKAGE  # noqa: E402  (the node list, without rclpy)

VERSION = re.search(r"<version>(.+?)</version>", (ROOT / "package.xml").read_text()).group(1)


def data_files():
    files = [
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ]
    by_dir = {}  # share/sling_ros/<folder>[/<subfolder>] -> its files
    for folder in ("config", "launch", "msg_docs"):
        for path in sorted((ROOT / folder).rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts:
                rel = path.parent.relative_to(ROOT).as_posix()
                by_dir.setdefault(f"share/{PACKAGE}/{rel}", []).append(str(path.relative_to(ROOT)))
    return files + sorted(by_dir.items())


setup(
    name=PACKAGE,
    version=VERSION,
    description="Hardware-in-the-loop controller stack for a tether sling (ROS 2 Jazzy)",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*", *(n.executable for n in NODES)]),
    data_files=data_files(),
    install_requires=[
        "ros-jazzy-rclpy[fastrtps]==7.1.6",
        "ros-jazzy-common-interfaces==5.3.6",
        "numpy==2.4.6",
        "scipy==1.17.1",
        "matplotlib==3.11.2",
        "PyYAML==6.0.4",
        "rosbags==0.11.9",
        # MCAP files written and recovered with the library rosbag2's MCAP plugin uses
        "mcap==1.6.0",
        "zstandard==0.26.0",
        "numba==0.68.1",  # compiles the dynamics kernel (sling_ros/core/dynamics.py)
        # the drive layer (sling_ros/drives): CANopen over python-can; the emulator's
        # bus bridge to other processes, bound to 127.0.0.1
        "canopen==2.4.1",
        "python-can==4.6.1",
        "python-can-remote==0.3.0",
        # sling study: its table as Parquet, its progress bar, and a Dask cluster's
        # executor for a study bigger than one machine
        "pyarrow==26.0.1",
        "tqdm==4.70.1",
        "dask==2026.8.0",
        "distributed==2026.8.0",
    ],
    extras_require={
        "test": ["pytest==9.2.0", "pytest-timeout==2.4.0",
                 "pytest-rerunfailures==16.7", "sympy==1.14.0",
                 "colcon-common-extensions==0.3.0", "colcon-core==0.21.3",
                 # decodes the MCAP files from their own schemas, independently of rosbags
                 "mcap-ros2-support==0.6.0"],
    },
    entry_points={
        "console_scripts": ["sling = sling_ros.cli.main:main"]
        + [f"{node.executable} = {node.entry}" for node in NODES],
    },
    zip_safe=True,
)
