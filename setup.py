"""ament_python package ``trussbot_ros``: ships the ``trussbot_core`` library and the ROS 2 nodes."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "trussbot_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["trussbot_core", "trussbot_core.*", "trussbot_ros", "trussbot_ros.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml") + glob("config/*.rviz") + glob("config/*.xml"))),
    ],
    package_data={"trussbot_core": ["data/*.yaml", "data/*.npz"]},
    include_package_data=True,
    python_requires=">=3.11",
    install_requires=[
        "setuptools",
        "numpy>=1.26",
        "scipy>=1.11",
        "PyYAML>=6.0",
        "trimesh>=4.0",
        "matplotlib>=3.6",
        # animate.py: GIFs through matplotlib's Pillow writer (MP4 needs an ffmpeg executable)
        "Pillow>=9",
        "tqdm>=4.64",
        "coal>=3.0",
        "rosbags>=0.10",
        "pyserial>=3.5",
        "threadpoolctl>=3.1",
        # compiled.py: the step's per-vertex loops (0.59: the first with Python 3.12, Jazzy's)
        "numba>=0.59",
        # lapack.py: scipy's LAPACK routines registered as symbols for the compiled kernels (numba's own compiler)
        "llvmlite>=0.42",
        # trussbot view: 3D viewer in the browser; the web client ships inside the wheel
        "viser>=1.0,<2",
        # trussbot optimize: CMA-ES and the Dask cluster that runs its evaluations
        "cma>=3.3",
        "dask>=2023.12",
        "distributed>=2023.12",
    ],
    extras_require={
        "test": ["pytest>=7", "mcap>=1.1", "mcap-ros2-support>=0.5", "python-fcl>=0.7", "ruff", "mypy"],
    },
    zip_safe=True,
    maintainer="trussbot developers",
    maintainer_email="dev@trussbot.invalid",
    description="TrussBot stiffness model, simulator and ROS 2 nodes",
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "trussbot = trussbot_core.cli:main",
            "sim_node = trussbot_ros.sim_node:main",
            "actuation_node = trussbot_ros.actuation_node:main",
            "gait_node = trussbot_ros.gait_node:main",
            "hardware_bridge = trussbot_ros.hardware_bridge:main",
            "bag_recorder = trussbot_ros.bag_recorder:main",
        ],
        # what trussbot_core's command line needs from the ROS layer (trussbot_core/plugins.py)
        "trussbot.run_recorders": ["rosbag2 = trussbot_ros.offline_bag:RunBagWriter"],
        "trussbot.viewer_sources": [
            "bag = trussbot_ros.bag_frames:load_bag",
            "live = trussbot_ros.live_view:serve_live",
        ],
    },
)
