import subprocess
import sys


def test_importing_core_pulls_in_no_ros_torch_or_simulator():
    code = ("import sys, actsync_ros.core, actsync_ros.core.synthetic; "
            "bad = [m for m in ('rclpy', 'torch', 'robosuite', 'mujoco', 'h5py') "
            "if m in sys.modules]; print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == ""
