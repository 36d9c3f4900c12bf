"""The shift search: the gate's confidence over the estimate's own peak, the edge rule, and a
range that widens itself when the estimate lies on its edge or the coupling is weak."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from actsync_ros.core import AuditConfig, Corpus, Episode, audit, label_shift
from actsync_ros.core.search import peak, peak_confidence, select_shift, widen_steps
from test.builders import slow_arm_episodes

NAMES = [f"joint{i}" for i in range(7)]


def _arm_corpus(n: int, delay: int, seed: int = 0) -> Corpus:
    S, A = slow_arm_episodes(n, delay, seed=seed)
    eps = tuple(Episode(states={"observation.state": s.astype(np.float64)},
                        actions=a.astype(np.float64), episode_id=f"episode_{i}")
                for i, (s, a) in enumerate(zip(S, A)))
    return Corpus(eps, ("observation.state",), 1 / 30, (),
                  {"action_names": NAMES, "state_names": NAMES})


@pytest.fixture(scope="module")
def slow_arm() -> Corpus:
    return _arm_corpus(40, 25)


def test_a_sharp_minimum_keeps_the_papers_gap():
    shifts = np.arange(-5, 6)
    scores = np.array([9, 8, 7, 6, 5, 1, 4, 5, 6, 7, 8], dtype=float)
    paper = select_shift(shifts, scores)
    assert paper is not None and paper.confidence == pytest.approx(0.75)
    assert peak(shifts, 0, np.zeros(11, dtype=np.int64)) == (0, 0)
    assert peak_confidence(shifts, scores, 0, np.zeros(11, dtype=np.int64)) == pytest.approx(
        paper.confidence)


def test_a_broad_minimum_is_measured_against_the_shifts_beyond_its_peak():
    shifts = np.arange(-6, 7)
    scores = np.array([2.0, 1.9, 1.8, 1.5, 1.02, 1.01, 1.0, 1.01, 1.02, 1.5, 1.8, 1.9, 2.0])
    picked = np.array([0, 0, 0, 0, 10, 40, 100, 40, 10, 0, 0, 0, 0])
    paper = select_shift(shifts, scores)
    assert paper is not None and paper.confidence < 0.01   # the runner-up is a neighbour
    lo, hi = peak(shifts, 0, picked)
    assert (lo, hi) == (-2, 2)
    assert peak_confidence(shifts, scores, 0, picked) == pytest.approx(1 - 1.0 / 1.5)


def test_a_peak_that_reaches_the_edge_has_no_confidence():
    shifts = np.arange(-4, 5)
    scores = np.array([1.0, 1.5, 2, 2, 2, 2, 2, 2, 2])
    assert peak_confidence(shifts, scores, -4, np.zeros(9, dtype=np.int64)) == 0.0
    assert peak_confidence(shifts, scores, -3, np.array([50, 150, 0, 0, 0, 0, 0, 0, 0])) == 0.0


def test_the_range_doubles_up_to_its_cap():
    assert widen_steps(15, 60) == [30, 60]
    assert widen_steps(10, 25) == [20, 25]
    assert widen_steps(10, 10) == []


def test_a_slow_arm_past_the_default_range_is_found_by_widening(slow_arm):
    r = audit(slow_arm)
    assert r.search is not None
    assert (r.search.initial_max_shift, r.search.widened, r.search.at_edge) == (15, True, False)
    assert r.max_shift == r.search.max_shift >= 30
    assert abs(r.shift + 25) <= 1 and r.action_model == "target"
    assert r.confidence >= 0.05 and r.decision != "abstain"
    d = r.to_dict()
    assert d["search"] == {"initial_max_shift": 15, "max_shift": r.max_shift, "widened": True,
                           "at_edge": False}
    assert d["max_shift_s"] == pytest.approx(r.max_shift / 30)
    assert d["confidence_paper"] is not None and d["confidence_paper"] <= d["confidence"] + 1e-9


@pytest.mark.parametrize("k", [-4, -2, 2, 4])
def test_injected_shifts_move_the_widened_estimate_exactly(slow_arm, k):
    base = audit(slow_arm).shift
    assert audit(label_shift(slow_arm, k)).shift == base - k


def test_a_given_range_is_searched_as_given_and_an_edge_estimate_abstains(slow_arm):
    for r in (audit(slow_arm, max_shift_s=0.5), audit(slow_arm, max_shift=15)):
        assert r.search is not None and not r.search.widened and r.max_shift == 15
        assert r.decision == "abstain"
    edge = audit(slow_arm, max_shift=15, action_model="target")
    assert edge.search is not None and edge.search.at_edge   # the estimate or its peak
    assert edge.decision == "abstain"
    assert "at the search edge: widen with --max-shift-s" in edge.reasons[0]
    # with widening off, the same audit never widens
    cfg = dataclasses.replace(AuditConfig(), max_shift_cap_s=None)
    assert not audit(slow_arm, config=cfg).search.widened  # type: ignore[union-attr]


def test_a_range_given_in_a_mapping_turns_widening_off():
    assert AuditConfig().max_shift_cap_s == 2.0
    assert AuditConfig.from_mapping({"max_shift_s": 1.0}).max_shift_cap_s is None
    assert AuditConfig.from_mapping({"max_shift": 12}).max_shift_cap_s is None
    both = AuditConfig.from_mapping({"max_shift_s": 0.5, "max_shift_cap_s": 1.5})
    assert both.max_shift_cap_s == 1.5


def test_a_circular_shift_of_the_slow_arm_abstains(slow_arm):
    rng = np.random.default_rng(5)
    eps = [dataclasses.replace(e, actions=np.roll(e.actions, int(rng.integers(40, 200)), axis=0))
           for e in slow_arm.episodes]
    r = audit(slow_arm.with_episodes(eps))
    assert r.decision == "abstain" and r.search is not None and r.search.widened


def test_auto_ranks_models_by_what_they_explain_beyond_the_arms_own_motion(slow_arm):
    r = audit(slow_arm)
    # the delta model's actions-only part gains more over the mean than the target model
    # does over the momentum model; what the actions add beyond the motion decides
    delta = audit(slow_arm, action_model="delta")
    assert delta.coupling is not None and r.coupling is not None
    assert delta.coupling > r.coupling
    assert r.action_model == "target" and r.action_model_reason.startswith("auto: target")


def test_a_second_mode_that_resamples_pick_belongs_to_the_peak():
    shifts = np.arange(-6, 7)
    scores = np.array([1.01, 1.05, 1.3, 1.4, 1.1, 1.02, 1.0, 1.02, 1.2, 1.5, 1.8, 1.9, 2.0])
    picked = np.array([30, 0, 0, 0, 0, 20, 130, 20, 0, 0, 0, 0, 0])  # 15 % pick the edge
    assert peak(shifts, 0, picked) == (-6, 1)
    assert peak_confidence(shifts, scores, 0, picked) == 0.0
    few = np.array([3, 0, 0, 0, 0, 20, 157, 20, 0, 0, 0, 0, 0])      # 1.5 %: left out
    assert peak(shifts, 0, few) == (-1, 1)


def test_a_second_mode_inside_the_peak_is_a_rival():
    shifts = np.arange(-6, 7)
    scores = np.array([1.5, 1.4, 1.3, 1.2, 1.1, 1.03, 1.0, 1.1, 1.2, 1.02, 1.3, 1.6, 1.7])
    picked = np.array([0, 0, 0, 0, 0, 10, 120, 10, 10, 50, 0, 0, 0])
    assert peak(shifts, 0, picked) == (-1, 3)
    assert peak_confidence(shifts, scores, 0, picked) == pytest.approx(1 - 1.0 / 1.02)
