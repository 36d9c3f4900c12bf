from glob import glob

from setuptools import find_packages, setup

package_name = "actsync_ros"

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
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="actsync_ros maintainers",
    maintainer_email="maintainers@actsync.invalid",
    description="Audit and repair temporal action-label misalignment in robot demonstrations",
    license="MIT",
    entry_points={
        "console_scripts": [
            "actsync = actsync_ros.cli.main:main",
            "monitor = actsync_ros.ros.monitor:main",
            "sim_teleop = actsync_ros.ros.sim_teleop:main",
            "dashboard = actsync_ros.ros.dashboard:main",
        ],
    },
)
