"""The monitor's logic is rclpy-free; the offline replay does not reach into the ROS adapter."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "actsync_ros"


def _imports(path: Path) -> set[str]:
    """Absolute names of the modules ``path`` imports (relative imports resolved)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = parts[:len(parts) - node.level] if node.level else []
            out.add(".".join([*base, *(node.module.split(".") if node.module else [])]))
    return out


def test_monitor_and_replay_sources_import_neither_rclpy_nor_the_ros_adapter() -> None:
    files = [*sorted((PACKAGE / "monitor").glob("*.py")), PACKAGE / "eval" / "monitor_replay.py"]
    for f in files:
        bad = sorted(m for m in _imports(f)
                     if m.split(".")[0] in ("rclpy", "diagnostic_msgs", "std_msgs",
                                            "geometry_msgs", "sensor_msgs")
                     or m.startswith("actsync_ros.ros"))
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"


def test_ros_adapter_imports_the_monitor_not_the_other_way() -> None:
    ros = {m for f in (PACKAGE / "ros").glob("*.py") for m in _imports(f)}
    assert "actsync_ros.monitor.session" in ros and "actsync_ros.monitor.config" in ros
    for gone in ("session", "window", "buffers", "config"):
        assert not (PACKAGE / "ros" / f"{gone}.py").exists(), f"ros/{gone}.py is back"


def test_importing_the_monitor_and_the_replay_loads_no_rclpy() -> None:
    code = ("import sys, actsync_ros.monitor, actsync_ros.monitor.worker, "
            "actsync_ros.eval.monitor_replay; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy' "
            "or m.startswith('actsync_ros.ros')); print(bad); assert not bad")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
