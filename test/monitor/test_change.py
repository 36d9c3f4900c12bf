"""The CUSUM shift-change detector on hand-made score curves."""
from __future__ import annotations

import math

import numpy as np
import pytest

from actsync_ros.monitor.change import ShiftChangeDetector, evidence

SHIFTS = list(range(-4, 5))


def curve(best: int, gap: float, runner_up: int | None = None, runner_gap: float = 0.0
          ) -> list[float]:
    """Losses over SHIFTS: 1 at ``best``; ``runner_up`` at 1 + runner_gap; the rest 1 + gap."""
    out = []
    for r in SHIFTS:
        if r == best:
            out.append(1.0)
        elif r == runner_up:
            out.append(1.0 + runner_gap)
        else:
            out.append(1.0 + gap)
    return out


def settled(ref: int = 0, drift: float = 0.2, threshold: float = 5.0,
            settle: int = 3) -> ShiftChangeDetector:
    d = ShiftChangeDetector(drift, threshold, settle)
    for _ in range(settle + 1):      # adopted, then ``settle`` full windows pooled
        d.update(SHIFTS, curve(ref, 0.5), confident=ref, window_full=True)
    assert (d.reference, d.final) == (ref, True)
    return d


def test_evidence_is_the_relative_loss_an_alternative_saves() -> None:
    ev = evidence([0, 1, 2], [2.0, 1.0, None], reference=0)
    assert ev == {1: 0.5}                      # no finite loss for 2: no evidence
    assert evidence([0, 1], [4.0, 8.0], 0) == {1: -1.0}   # clipped to [-1, 1]
    assert evidence([0, 1], [float("nan"), 1.0], 0) == {}
    assert evidence([0, 1], [1.0, 1.0], 5) == {}          # reference not searched


def test_the_first_confident_audit_is_adopted_provisionally() -> None:
    d = ShiftChangeDetector(0.2, 5.0, 3)
    assert d.update(SHIFTS, curve(2, 0.01), confident=None, window_full=False).kind == "none"
    step = d.update(SHIFTS, curve(2, 0.5), confident=2, window_full=False)
    assert (step.kind, step.new, d.final) == ("adopted", 2, False)


def test_while_the_window_grows_the_shift_follows_the_estimate_without_alarm() -> None:
    d = ShiftChangeDetector(0.2, 5.0, 3)
    d.update(SHIFTS, curve(-3, 0.5), confident=-3, window_full=False)
    step = d.update(SHIFTS, curve(-2, 0.5), confident=-2, window_full=False)
    assert (step.kind, step.old, step.new, d.final) == ("settled", -3, -2, False)


def test_full_windows_are_pooled_before_the_shift_is_final() -> None:
    d = ShiftChangeDetector(0.2, 5.0, 3)
    d.update(SHIFTS, curve(-3, 0.5), confident=-3, window_full=False)
    # full windows: one says -3 by a hair, two say -2 clearly; pooled, -2 wins
    d.update(SHIFTS, curve(-3, 0.5, -2, 0.01), confident=-3, window_full=True)
    d.update(SHIFTS, curve(-2, 0.5, -3, 0.3), confident=-2, window_full=True)
    assert not d.final
    # audits too weak to decide are not pooled
    d.update(SHIFTS, curve(-3, 0.02), confident=None, window_full=True)
    assert not d.final
    step = d.update(SHIFTS, curve(-2, 0.5, -3, 0.3), confident=-2, window_full=True)
    assert (step.kind, d.reference, d.final) == ("final", -2, True)


def test_a_sustained_better_shift_is_a_change_after_the_threshold_is_crossed() -> None:
    d = settled(ref=2)
    gain = 0.5 / 1.5                            # L(ref) = 1.5, L(4) = 1: saves a third
    per_audit = gain - d.drift
    n = math.floor(d.threshold / per_audit) + 1
    for i in range(n - 1):
        step = d.update(SHIFTS, curve(4, 0.5), confident=4, window_full=True)
        assert step.kind == "none", i
        assert step.statistic == pytest.approx((i + 1) * per_audit)
    step = d.update(SHIFTS, curve(4, 0.5), confident=4, window_full=True)
    assert (step.kind, step.old, step.new) == ("changed", 2, 4)
    assert d.reference == 4 and d.statistic == 0.0


def test_excursions_below_the_drift_never_accumulate() -> None:
    d = settled(ref=0)
    rng = np.random.default_rng(0)
    for _ in range(5000):
        # a neighbour that sometimes fits a little better: at most 0.15 < drift 0.2
        step = d.update(SHIFTS, curve(0, 0.5, 1, float(rng.uniform(-0.15, 0.3))),
                        confident=0, window_full=True)
        assert step.kind == "none"
    assert d.statistic == 0.0


def test_evidence_for_two_alternatives_is_kept_apart() -> None:
    d = settled(ref=0, threshold=1.0)
    for _ in range(3):          # 1 and -1 take turns at saving 0.5: each gains 0.3, loses 0.7
        assert d.update(SHIFTS, curve(1, 1.0, 0, 1.0), confident=1,
                        window_full=True).kind == "none"
        assert d.update(SHIFTS, curve(-1, 1.0, 0, 1.0), confident=-1,
                        window_full=True).kind == "none"


def test_provisional_again_after_a_reset_keeps_the_last_word() -> None:
    d = settled(ref=2)
    d.provisional()
    assert (d.reference, d.final, d.statistic) == (2, False, 0.0)
    step = d.update(SHIFTS, curve(3, 0.5), confident=3, window_full=False)
    assert step.kind == "settled"               # not a change: the window is growing again


def test_a_window_that_holds_the_change_is_a_change_at_once_and_reported_once() -> None:
    d = settled(ref=0)
    # the audit split its window: 0 on the older blocks, 3 on the newer; the whole-window
    # curve still prefers 0 (most of the window is old)
    step = d.update(SHIFTS, curve(0, 0.5), confident=0, window_full=True, segments=[0, 3])
    assert (step.kind, step.old, step.new, step.segments) == ("changed", 0, 3, (0, 3))
    assert d.reference == 3
    # the same change stays in the window: no second alarm, and its mixed curve is no CUSUM
    # evidence for going back to 0
    for _ in range(20):
        step = d.update(SHIFTS, curve(0, 0.5), confident=0, window_full=True, segments=[0, 3])
        assert step.kind == "none" and d.statistic == 0.0
    step = d.update(SHIFTS, curve(3, 0.5), confident=3, window_full=True, segments=[3])
    assert (step.kind, d.reference) == ("none", 3)       # the old part slid out: one run


def test_a_window_change_the_cusum_confirmed_first_is_not_reported_again() -> None:
    d = settled(ref=2)
    while d.update(SHIFTS, curve(4, 0.5), confident=4, window_full=True).kind != "changed":
        pass
    step = d.update(SHIFTS, curve(4, 0.5), confident=4, window_full=True, segments=[2, 4])
    assert step.kind == "none"
    step = d.update(SHIFTS, curve(4, 0.5), confident=4, window_full=True, segments=[4, -1])
    assert (step.kind, step.old, step.new) == ("changed", 4, -1)   # a new change


def test_a_window_that_holds_a_change_before_the_shift_is_final_still_alarms() -> None:
    d = ShiftChangeDetector(0.2, 5.0, 3)
    step = d.update(SHIFTS, curve(0, 0.5), confident=0, window_full=False, segments=[0, 3])
    assert (step.kind, step.old, step.new, d.final) == ("changed", None, 3, False)
    step = d.update(SHIFTS, curve(0, 0.5), confident=0, window_full=False, segments=[0])
    assert step.kind == "settled"          # one run again: the growing window decides


@pytest.mark.parametrize("args, match", [((-0.1, 1.0), "drift"), ((0.1, 0.0), "threshold"),
                                         ((0.1, 1.0, 0), "settle_audits")])
def test_invalid_settings_are_refused(args: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ShiftChangeDetector(*args)
