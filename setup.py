import re
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

package_name = "actsync_ros"
HERE = Path(__file__).resolve().parent

#: what `pip install .` brings: the audit, repair and every offline reader (RoboMimic HDF5,
#: LeRobot v2.1/v3.0, ROS 1/ROS 2 bags, MCAP) and the HTML report
CORE = ["numpy", "scipy", "scikit-learn", "threadpoolctl", "h5py", "pyyaml", "rosbags",
        "apsw", "backports.zstd", "lz4", "mcap", "zstandard", "pyarrow", "tqdm"]
_ROS = ["ros-jazzy-rclpy", "ros-jazzy-std-msgs", "ros-jazzy-sensor-msgs",
        "ros-jazzy-geometry-msgs", "ros-jazzy-diagnostic-msgs",
        "ros-jazzy-nav-msgs", "ros-jazzy-trajectory-msgs"]
#: the adapters' extras (the commands that need each one name it when it is missing)
EXTRAS = {
    "ros": _ROS,                                    # actsync monitor, the node
    "sim": ["robosuite", "mujoco"],                 # generate, record-sim, raw robosuite demos
    "learn": ["torch", "matplotlib"],               # validate (with sim)
    "ray": ["ray"],                                 # audit --engine ray
    "dashboard": _ROS,                              # actsync dashboard (a ROS 2 node)
    "test": ["pytest", "pytest-cov", "pytest-repeat", "pytest-rerunfailures", "pytest-xdist",
             "execnet", "hypothesis", "coverage", "ruff", "mypy", "websocket-client"],
}


def _norm(name):
    return re.sub(r"[-_.]+", "-", name).lower()


def _pins():
    """name -> 'name==version' from requirements.txt, the one place versions are pinned
    (None where the file is not beside setup.py: a ROS workspace that links only the
    package's own files, whose dependencies rosdep installs, builds with the bare names)."""
    req = HERE / "requirements.txt"
    if not req.is_file():
        return None
    pins = {}
    for line in req.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if "==" in line:
            pins[_norm(line.split("==", 1)[0])] = line
    return pins


#: environment markers: Python 3.14 has zstd in its standard library (compression.zstd)
MARKERS = {"backports.zstd": 'python_version < "3.14"'}


def _pinned(names):
    pins = _pins()
    missing = [n for n in names if pins is not None and _norm(n) not in pins]
    if missing:
        raise SystemExit(f"setup.py: not pinned in requirements.txt: {', '.join(missing)}")
    return [(pins or {}).get(_norm(n), n) + (f"; {MARKERS[n]}" if n in MARKERS else "")
            for n in names]


extras = {k: _pinned(v) for k, v in EXTRAS.items()}
extras["all"] = sorted({p for v in extras.values() for p in v})

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "benchmarks"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml") + glob("config/*.json")),
        ("share/" + package_name + "/launch", glob("launch/*")),
    ],
    package_data={"actsync_ros.data": ["*.hdf5"]},
    include_package_data=True,
    python_requires=">=3.11",
    install_requires=_pinned(CORE),
    extras_require=extras,
    zip_safe=True,
    maintainer="actsync_ros maintainers",
    maintainer_email="maintainers@actsync.invalid",
    description="Audit and repair temporal action-label misalignment in robot demonstrations",
    license="MIT",
    entry_points={
        "console_scripts": [
            "actsync = actsync_ros.cli.main:main",
            # the ROS executables (ros2 run actsync_ros ...); each names its missing extra
            "monitor = actsync_ros.cli.main:monitor_script",
            "sim_teleop = actsync_ros.cli.main:sim_teleop_script",
            "dashboard = actsync_ros.cli.main:dashboard_script",
        ],
    },
)
