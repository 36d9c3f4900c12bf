"""The import directions of the layout (../shared/STYLE.md), read from the source: every
``import`` statement counts, at module level, inside a function or under ``TYPE_CHECKING``,
and the package root is a module like any other."""
from __future__ import annotations

import ast
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "actsync_ros"

#: which subpackages each one may import (besides itself and the leaves); the package root,
#: the composition root ``api`` (the reader table, which eval and learn read through) and the
#: command line sit above the rest
ALLOWED = {
    "core": set(),
    "io": {"core"},
    "monitor": {"core", "io"},
    "engine": {"core", "io"},
    "sim": {"core", "io"},
    "learn": {"core", "io", "sim", "api"},
    "ros": {"core", "io", "monitor", "sim"},
    "eval": {"core", "io", "monitor", "engine", "sim", "learn", "api"},
    "data": {"io"},
}
#: modules every layer may import; they import nothing of the package themselves
LEAVES = {"_version"}
#: third-party packages a subpackage must never import
FORBIDDEN = {
    "core": {"rclpy", "torch", "robosuite", "mujoco", "h5py", "rosbags", "ray"},
    "io": {"rclpy", "torch", "robosuite", "mujoco"},
    "monitor": {"rclpy", "torch", "robosuite", "mujoco"},
    "eval": {"rclpy"},
    "engine": {"rclpy", "torch", "robosuite", "mujoco"},
}


def _module(f: Path) -> str:
    parts = f.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module(f) for f in PKG.rglob("*.py")}


def _imports() -> dict[str, set[str]]:
    """Module -> the modules of the package (and third-party names) it imports, from every
    import statement in it. ``from pkg import name`` imports ``pkg.name`` when that is a
    module, and the package ``pkg`` otherwise."""
    out: dict[str, set[str]] = defaultdict(set)
    for f in sorted(PKG.rglob("*.py")):
        mod = _module(f)
        here = mod.split(".") if f.name == "__init__.py" else mod.split(".")[:-1]
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here[:len(here) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                subs = [f"{target}.{a.name}" for a in node.names]
                named = [s for s in subs if s in MODULES]
                out[mod].update(named)
                if len(named) < len(subs) or node.module:
                    out[mod].add(target)
            elif isinstance(node, ast.Import):
                out[mod].update(a.name for a in node.names)
    return out


def _layer(mod: str) -> str:
    """The subpackage or top-level module a module belongs to; the package root is
    ``(top)``."""
    parts = mod.split(".")
    if len(parts) > 1 and ((PKG / parts[1]).is_dir() or (PKG / f"{parts[1]}.py").exists()):
        return parts[1]
    return "(top)"


def test_each_layer_imports_only_the_layers_below_it():
    wrong = []
    for mod, targets in _imports().items():
        layer = _layer(mod)
        for t in targets:
            if t.split(".")[0] == "actsync_ros":
                other = _layer(t)
                if layer in LEAVES and t != mod:
                    wrong.append(f"{mod} imports {t} (a leaf imports nothing of the package)")
                elif layer in ALLOWED and other != layer and other not in LEAVES \
                        and other not in ALLOWED[layer]:
                    wrong.append(f"{mod} imports {t}")
            elif t.split(".")[0] in FORBIDDEN.get(layer, ()):
                wrong.append(f"{mod} imports {t}")
    assert not wrong, "\n".join(sorted(wrong))


def _cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import cycle of ``graph`` (module -> modules it imports), or []."""
    seen: dict[str, int] = {}
    cycle: list[str] = []

    def visit(m: str, path: list[str]) -> bool:
        seen[m] = 1
        for n in sorted(graph[m]):
            # a package's __init__ importing its own submodules is how packages work; a
            # submodule importing its package's __init__ is not exempt
            if n.startswith(m + "."):
                continue
            if seen.get(n) == 1:
                cycle.extend(path[path.index(n):] + [n])
                return True
            if n not in seen and visit(n, [*path, n]):
                return True
        seen[m] = 2
        return False

    for m in sorted(graph):
        if m not in seen and visit(m, [m]):
            break
    return cycle


def test_no_import_cycles_between_modules():
    """Every import counts: one inside a function or under TYPE_CHECKING still ties the two
    modules together, so a cycle through it is a circle in the design."""
    graph: dict[str, set[str]] = defaultdict(set)
    for mod, targets in _imports().items():
        graph[mod].update(t for t in targets if t in MODULES and t != mod)
    cycle = _cycle(graph)
    assert not cycle, " -> ".join(cycle)


def test_importing_io_and_the_monitor_logic_pulls_in_no_simulator_or_ros():
    code = ("import sys, actsync_ros.io, actsync_ros.io.bags, actsync_ros.io.lerobot, "
            "actsync_ros.monitor, actsync_ros.eval.monitor_replay; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'torch', "
            "'robosuite', 'mujoco') or m.startswith(('actsync_ros.sim', 'actsync_ros.ros'))];"
            " print(','.join(sorted(bad)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == ""
