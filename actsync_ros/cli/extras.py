"""Which commands need an optional extra, and the one line that names it when it is missing.

`pip install actsync_ros` brings the audit, repair, the HTML report and every offline reader;
the adapters' heavy dependencies come with extras (setup.py): ``ros``, ``sim``, ``learn``,
``ray``, ``dashboard``. A command whose extra is missing stops before it imports anything
heavy, with exit 2 and ``actsync validate needs the learn and sim extras: pip install
'actsync_ros[learn,sim]'``.
"""
from __future__ import annotations

import argparse
import importlib.util
from collections.abc import Sequence

__all__ = ["EXTRA_MODULES", "COMMAND_EXTRAS", "missing_extras", "missing_extra_message",
           "add_placeholder"]

_ROS = ("rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "diagnostic_msgs")

#: extra -> the top-level modules it provides (its packages are pinned in setup.py)
EXTRA_MODULES: dict[str, tuple[str, ...]] = {
    "ros": _ROS,
    "sim": ("robosuite", "mujoco"),
    "learn": ("torch",),
    "ray": ("ray",),
    "dashboard": _ROS,
}

#: command -> the extras it needs
COMMAND_EXTRAS: dict[str, tuple[str, ...]] = {
    "monitor": ("ros",),
    "dashboard": ("dashboard",),
    "sim-teleop": ("ros", "sim"),
    "generate": ("sim",),
    "record-sim": ("sim",),
    "validate": ("learn", "sim"),
}


def _present(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a broken parent package, a module without a spec
        return False


def missing_extras(command: str, engine: str | None = None) -> list[str]:
    """The extras ``command`` needs (and ``--engine ray`` needs) that are not installed."""
    needed = [*COMMAND_EXTRAS.get(command, ()), *(("ray",) if engine == "ray" else ())]
    return [x for x in needed if not all(_present(m) for m in EXTRA_MODULES[x])]


def missing_extra_message(command: str, missing: Sequence[str],
                          engine: str | None = None) -> str:
    """``actsync validate needs the learn extra: pip install 'actsync_ros[learn]'``."""
    what = f"actsync {command}" + (" --engine ray" if engine == "ray" and "ray" in missing
                                   else "")
    names = " and ".join(missing)
    plural = "extras" if len(missing) > 1 else "extra"
    return (f"{what} needs the {names} {plural}: pip install "
            f"'actsync_ros[{','.join(missing)}]'")


def add_placeholder(sub: argparse._SubParsersAction,  # type: ignore[type-arg]
                    name: str, text: str) -> None:
    """Register ``name`` without its options, whose module cannot be imported until its extra
    is installed: any arguments parse, and ``actsync`` then names the missing extra."""
    p = sub.add_parser(name, help=f"{text} (needs the {'/'.join(COMMAND_EXTRAS[name])} extra)",
                       add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER)
