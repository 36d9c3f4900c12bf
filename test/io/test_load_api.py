"""The Python API (`load`, `audit`): real keyword parameters, only documented errors, and one
session per input even when file stems collide (issue 10)."""
from __future__ import annotations

import inspect
import json
from pathlib import Path

import numpy as np
import pytest

import actsync_ros
from actsync_ros import audit, load
from actsync_ros.core import ConfigError, CoreError, Corpus, CorpusError, Episode, label_shift
from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.io import ReaderError
from actsync_ros.io.load import session_names
from test.conftest import write_corpus
from test.fuzz.promise import check


@pytest.fixture(scope="module")
def pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Two inputs with the same stem whose shifts disagree (0 and -3)."""
    root = tmp_path_factory.mktemp("pair")
    c = synthetic_corpus(60, seed=5)
    (root / "a").mkdir()
    (root / "b").mkdir()
    return (write_corpus(root / "a" / "x.hdf5", c),
            write_corpus(root / "b" / "x.hdf5", label_shift(synthetic_corpus(60, seed=6), 3)))


def test_same_stem_inputs_are_distinct_sessions_and_their_disagreement_shows(pair):
    corpus = load(*pair)
    assert corpus.sessions == ("a/x.hdf5", "b/x.hdf5")
    assert len({e.episode_id for e in corpus.episodes}) == corpus.n_episodes
    assert [n["named_by"] for n in corpus.meta["session_names"]] == ["path (stems collide)"] * 2
    report = audit(corpus)
    assert not report.sessions_agree and report.decision == "abstain"
    assert {s.id: s.shift for s in report.sessions} == {"a/x.hdf5": 0, "b/x.hdf5": -3}
    assert "sessions named by path where input file stems collide" in report.summary()


def test_same_stem_different_suffix_is_named_by_file_name(tmp_path: Path, pair):
    a, b = tmp_path / "lift.hdf5", tmp_path / "lift.h5"
    a.write_bytes(pair[0].read_bytes())
    b.write_bytes(pair[1].read_bytes())
    out = check(["audit", str(a), str(b), "--json", "-"], reads=[a, b])
    assert out.code == 0 and not out.broken, str(out)
    doc = json.loads(out.stdout)
    assert [s["id"] for s in doc["sessions"]] == ["lift.hdf5", "lift.h5"]
    assert doc["sessions_agree"] is False
    named = doc["input_meta"]["session_names"]
    assert [n["session"] for n in named] == ["lift.hdf5", "lift.h5"]


def test_session_names_rules(tmp_path: Path):
    names, moved = session_names([tmp_path / "a.hdf5", tmp_path / "b.hdf5"])
    assert names == ["a", "b"] and moved == [False, False]
    names, _ = session_names([tmp_path / "x" / "a.mcap", tmp_path / "y" / "a.mcap",
                              tmp_path / "c.bag"])
    assert names == ["x/a.mcap", "y/a.mcap", "c"]
    names, _ = session_names([tmp_path / "a.hdf5", tmp_path / "a.hdf5"])
    assert names[0] != names[1] and names[1].endswith("#2")


def test_single_input_keeps_its_stem(pair):
    assert load(pair[0]).sessions == ("x",)


def test_load_and_audit_show_their_keywords_in_help():
    load_params = inspect.signature(actsync_ros.load).parameters
    for name in ("state_keys", "state_topic", "action_topic", "sessions", "bag_config"):
        assert load_params[name].kind is inspect.Parameter.KEYWORD_ONLY
        assert load_params[name].default is None
        assert f"``{name}``" in (actsync_ros.load.__doc__ or "")
    audit_params = inspect.signature(actsync_ros.audit).parameters
    assert audit_params["config"].default is None
    assert audit_params["settings"].kind is inspect.Parameter.VAR_KEYWORD
    for name in ("max_shift", "estimator", "tau", "seed", "alpha",
                 "motion_percentile", "min_pairs", "repair_min_episodes"):
        assert f"``{name}``" in (actsync_ros.audit.__doc__ or "")
    assert "(10)" in (actsync_ros.audit.__doc__ or "")  # defaults are documented


def test_state_keys_may_be_a_comma_string(pair):
    c = load(pair[0], state_keys="robot0_eef_pos")
    assert c.state_keys == ("robot0_eef_pos",)


@pytest.mark.parametrize("bad", [5, None, "", b"x.hdf5"])
def test_load_refuses_a_non_path_with_a_reader_error(bad):
    with pytest.raises(ReaderError, match="must be a file or directory path"):
        load(bad)


def test_audit_refuses_non_corpus_and_non_config():
    with pytest.raises(CorpusError, match="expects a Corpus"):
        audit("data.hdf5")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="expects an AuditConfig"):
        audit(synthetic_corpus(4, seed=1), config={"tau": 0.2})  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="alpha expects a finite number"):
        audit(synthetic_corpus(4, seed=1), alpha=float("inf"))
    with pytest.raises(ConfigError, match="unknown audit setting"):
        audit(synthetic_corpus(4, seed=1), alpah=0.1)


def _with(corpus: Corpus, i: int, **change: object) -> Corpus:
    e = corpus.episodes[i]
    new = Episode(states=change.get("states", e.states),  # type: ignore[arg-type]
                  actions=change.get("actions", e.actions),  # type: ignore[arg-type]
                  episode_id=e.episode_id, session=e.session)
    return corpus.with_episodes([*corpus.episodes[:i], new, *corpus.episodes[i + 1:]])


def test_hand_built_corpora_with_inconsistent_shapes_are_corpus_errors():
    c = synthetic_corpus(10, seed=2)
    e = c.episodes[3]
    wide = {k: np.concatenate([v, v[:, :1]], axis=1) for k, v in e.states.items()}
    with pytest.raises(CorpusError, match="has width 4, earlier episodes have 3"):
        audit(_with(c, 3, states=wide))
    with pytest.raises(CorpusError, match="numeric array"):
        audit(_with(c, 3, states={k: np.array(1.0) for k in e.states}))
    with pytest.raises(CorpusError, match="numeric"):
        audit(_with(c, 0, actions=np.full(c.episodes[0].actions.shape, "a")))
    eps = [Episode(x.states, x.actions[:, :0], x.episode_id) for x in c.episodes]
    with pytest.raises(CorpusError, match="d >= 1"):
        audit(c.with_episodes(eps))


def test_documented_errors_share_one_base():
    assert issubclass(ReaderError, CoreError) and issubclass(CorpusError, CoreError)
    assert issubclass(ConfigError, CoreError)
