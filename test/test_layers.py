"""The import directions of the layout (../shared/STYLE.md), read from the source: every
``import`` statement, at module level or inside a function, counts."""
from __future__ import annotations

import ast
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "actsync_ros"

#: which subpackages each one may import (besides itself); the top-level package and the
#: command line sit above everything
ALLOWED = {
    "core": set(),
    "io": {"core"},
    "monitor": {"core", "io"},
    "engine": {"core", "io"},
    "sim": {"core", "io"},
    "learn": {"core", "io", "sim"},
    "ros": {"core", "io", "monitor", "sim"},
    "eval": {"core", "io", "monitor", "engine", "sim", "learn"},
    "data": {"io"},
}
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


def _imports() -> dict[str, set[str]]:
    """Module -> the modules and packages it imports (absolute names)."""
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
                out[mod].add(target)
                for a in node.names:  # ``from . import x`` may name a submodule
                    out[mod].add(f"{target}.{a.name}")
            elif isinstance(node, ast.Import):
                out[mod].update(a.name for a in node.names)
    return out


def _layer(mod: str) -> str:
    """The subpackage a module belongs to; names on the package itself (``__version__``,
    ``load``) are the top level."""
    parts = mod.split(".")
    if len(parts) > 1 and ((PKG / parts[1]).is_dir() or (PKG / f"{parts[1]}.py").exists()):
        return parts[1]
    return "(top)"


def test_each_layer_imports_only_the_layers_below_it():
    wrong = []
    for mod, targets in _imports().items():
        layer = _layer(mod)
        if layer not in ALLOWED:
            continue
        for t in targets:
            if t.split(".")[0] == "actsync_ros":
                other = _layer(t)
                if other not in (layer, "(top)") and other not in ALLOWED[layer]:
                    wrong.append(f"{mod} imports {t}")
            elif t.split(".")[0] in FORBIDDEN.get(layer, ()):
                wrong.append(f"{mod} imports {t}")
    assert not wrong, "\n".join(sorted(wrong))


def test_no_import_cycles_between_modules():
    """Module-level imports only: a cycle there breaks importing; imports inside functions
    run later and may point anywhere the layers allow."""
    graph: dict[str, set[str]] = defaultdict(set)
    mods = {_module(f) for f in PKG.rglob("*.py")}
    for f in sorted(PKG.rglob("*.py")):
        mod = _module(f)
        here = mod.split(".") if f.name == "__init__.py" else mod.split(".")[:-1]
        for node in ast.parse(f.read_text(), str(f)).body:
            if isinstance(node, ast.ImportFrom) and node.level:
                base = here[:len(here) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
                subs = [f"{target}.{a.name}" for a in node.names]
                graph[mod].update(t for t in [target, *subs] if t in mods and t != mod)
    seen: dict[str, int] = {}
    cycle: list[str] = []

    def visit(m: str, path: list[str]) -> bool:
        seen[m] = 1
        for n in graph[m]:
            # a package's __init__ importing its own submodules is how packages work
            if m.startswith(n + ".") or n.startswith(m + "."):
                continue
            if seen.get(n) == 1:
                cycle.extend(path[path.index(n):] + [n] if n in path else [m, n])
                return True
            if n not in seen and visit(n, [*path, n]):
                return True
        seen[m] = 2
        return False

    for m in sorted(mods):
        if m not in seen and visit(m, [m]):
            break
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
