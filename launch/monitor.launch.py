"""Start the actsync live monitor with a params file (default: the installed example)."""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    default = os.path.join(get_package_share_directory("actsync_ros"), "config", "monitor.yaml")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default,
                              description="monitor parameters (sessions, topics, window)"),
        Node(package="actsync_ros", executable="monitor", name="actsync_monitor",
             output="screen", parameters=[LaunchConfiguration("params_file")]),
    ])
