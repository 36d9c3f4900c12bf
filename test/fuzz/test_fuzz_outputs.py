"""Fuzz the one rule for outputs: any writer, any output path (the input itself, a hard or
symbolic link to it, the config, the session map, a file inside an input bag, someone else's
file, a fresh path, a path in a missing folder), with or without --overwrite. An input is
never changed, someone else's file only with --overwrite, and a fresh path is written."""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from actsync_ros.core.perturb import label_shift
from actsync_ros.core.synthetic import synthetic_corpus
from test.cli.test_convert import make_bag
from test.conftest import write_corpus
from test.fuzz.promise import check, fuzz_examples, record

COMMANDS = ("audit --json", "repair", "corrupt", "convert")
TARGETS = ("input", "hardlink", "symlink", "symlink-dir", "config", "sessions", "in-bag",
           "bag-file", "other", "fresh", "missing-dir")
ALIASES = {"input", "hardlink", "symlink", "symlink-dir", "config", "sessions", "in-bag",
           "bag-file"}


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("src")
    return {"hdf5": write_corpus(d / "k2.hdf5", label_shift(synthetic_corpus(24, seed=2), 2)),
            "bag": make_bag(d / "bag", "mcap", n_ep=3)[0]}


def _argv(command: str, src: Path, out: Path, cfg: Path, sessions: Path) -> list[object]:
    extra = ["--config", cfg, "--sessions", sessions]
    return {"audit --json": ["audit", src, "--json", out, *extra],
            "repair": ["repair", src, out, "--shift", "-2", "--force", *extra],
            "corrupt": ["corrupt", src, out, "--shift", "1"],
            "convert": ["convert", src, "-o", out, *extra]}[command]


@settings(max_examples=fuzz_examples(40), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(command=st.sampled_from(COMMANDS), target=st.sampled_from(TARGETS),
       overwrite=st.booleans(), use_bag=st.booleans())
def test_no_output_path_ever_touches_an_input(sources: dict[str, Path], command: str,
                                              target: str, overwrite: bool,
                                              use_bag: bool) -> None:
    use_bag = use_bag and command in ("audit --json", "convert") or target in ("in-bag",
                                                                               "bag-file")
    if use_bag and command in ("repair", "corrupt"):
        command = "convert"
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        src = d / ("bag" if use_bag else "in.hdf5")
        if use_bag:
            shutil.copytree(sources["bag"], src)
        else:
            shutil.copy(sources["hdf5"], src)
        cfg, sessions = d / "cfg.yaml", d / "sessions.json"
        cfg.write_text("audit:\n  tau: 0.1\n")
        sessions.write_text(json.dumps({"demo_0": "a"}))
        other = d / "other.out"
        other.write_text("someone else's\n")
        bag_file = next(p for p in sorted(src.iterdir())) if use_bag else src
        out = {"input": src, "config": cfg, "sessions": sessions, "other": other,
               "fresh": d / "fresh.out", "missing-dir": d / "nope" / "x.out",
               "hardlink": d / "hard.out", "symlink": d / "sym.out",
               "symlink-dir": d / "linkdir" / src.name, "in-bag": src / "new.hdf5",
               "bag-file": bag_file}[target]
        if target == "hardlink" and src.is_file():
            os.link(src, out)
        elif target in ("hardlink", "symlink"):
            out.symlink_to(src)
        elif target == "symlink-dir":
            (d / "linkdir").symlink_to(d)
        argv = _argv(command, src, out, cfg, sessions) + (["--overwrite"] if overwrite else [])
        if command == "corrupt" and target in ("config", "sessions"):
            target = "other"  # corrupt reads neither: they are just someone else's files
        reads = [src] if command == "corrupt" else [src, cfg, sessions]
        if not (target == "other" and overwrite):
            reads.append(out if target == "other" else other)
        outcome = record("cli-outputs", check(argv, reads=reads, writes=[out]))
        assert not outcome.broken, outcome
        if target in ALIASES or target == "missing-dir" or (target == "other"
                                                             and not overwrite):
            assert outcome.code == 2, outcome
        elif target in ("fresh", "other"):
            assert outcome.code == 0 and out.exists(), outcome
