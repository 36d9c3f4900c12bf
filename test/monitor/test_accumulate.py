"""The session's accumulated evidence: exponentially weighted relative score curves."""
import numpy as np
import pytest

from actsync_ros.monitor.accumulate import EvidenceAccumulator

SHIFTS = list(range(-4, 5))


def _curve(best: int, depth: float = 0.2, scale: float = 1.0) -> list[float]:
    """A held-out loss curve with its minimum at ``best`` (relative dip ``depth``)."""
    return [scale * (1.0 + depth * min(1.0, abs(r - best) / 2)) for r in SHIFTS]


def _feed(acc: EvidenceAccumulator, curves: list, t0: float = 0.0, every: float = 2.0,
          coupling: float | None = 0.5, span: float = 30.0, weight: float = 1.0) -> float:
    t = t0
    for c in curves:
        t += every
        assert acc.add(SHIFTS, c, coupling, t - span, t, min(span, t), weight)
    return t


def test_a_steady_curve_gives_its_shift_and_evidence_grows_to_the_horizon() -> None:
    acc = EvidenceAccumulator(120.0)
    assert acc.estimate() is None
    _feed(acc, [_curve(-2, scale=s) for s in np.linspace(0.5, 3.0, 300)])
    est = acc.estimate()
    # the neighbours lose 10 % more than the best: the relative gap is 0.1 / 1.1
    assert est.shift == -2 and est.confidence == pytest.approx(0.1 / 1.1, rel=1e-6)
    # 2 s of new data per audit, decayed over 120 s: about 120 s of evidence
    assert est.evidence_s == pytest.approx(2.0 / (1 - np.exp(-2.0 / 120.0)), rel=0.02)
    assert est.coupling == pytest.approx(0.5, rel=1e-6)


def test_noise_between_two_neighbours_is_averaged_not_followed() -> None:
    rng = np.random.default_rng(0)
    acc = EvidenceAccumulator(120.0)
    picks = [-2 if rng.random() < 0.7 else -3 for _ in range(200)]
    curves = [np.array(_curve(p, depth=0.1)) * (1 + rng.normal(0, 0.01, len(SHIFTS)))
              for p in picks]
    _feed(acc, list(curves))
    assert acc.estimate().shift == -2


def test_old_evidence_decays_over_the_horizon() -> None:
    acc = EvidenceAccumulator(60.0)
    t = _feed(acc, [_curve(0)] * 100)
    assert acc.estimate().shift == 0
    _feed(acc, [_curve(3)] * 60, t0=t)       # two horizons of the other shift
    assert acc.estimate().shift == 3


def test_reset_takes_only_windows_after_the_change() -> None:
    acc = EvidenceAccumulator(120.0)
    t = _feed(acc, [_curve(0)] * 50)
    acc.reset(since=t)
    assert acc.estimate() is None
    # windows reaching back before the reset hold data of the old shift: not taken
    assert not acc.add(SHIFTS, _curve(0), 0.5, t - 28.0, t + 2.0, 30.0)
    assert acc.add(SHIFTS, _curve(-3), 0.5, t + 1.0, t + 31.0, 30.0)
    assert acc.estimate().shift == -3


def test_a_window_that_brings_nothing_new_or_no_finite_loss_is_not_taken() -> None:
    acc = EvidenceAccumulator(120.0)
    assert acc.add(SHIFTS, _curve(1), 0.5, 0.0, 10.0, 10.0)
    assert not acc.add(SHIFTS, _curve(1), 0.5, 0.0, 10.0, 10.0)
    assert not acc.add(SHIFTS, [None] * len(SHIFTS), 0.5, 0.0, 12.0, 12.0)
    acc.rebase()                              # the stamps went back (a bag loop)
    assert acc.add(SHIFTS, _curve(1), 0.5, 0.0, 4.0, 4.0)
    assert acc.estimate().audits == 2


def test_light_audits_do_not_steer_the_verdict() -> None:
    acc = EvidenceAccumulator(120.0)
    _feed(acc, [_curve(-4, depth=0.5)] * 10, weight=0.05)     # growing windows
    _feed(acc, [_curve(0)] * 10, t0=20.0)
    assert acc.estimate().shift == 0


def test_weak_coupling_over_the_horizon() -> None:
    acc = EvidenceAccumulator(120.0)
    _feed(acc, [_curve(0, depth=0.01)] * 40, coupling=0.02)
    assert acc.estimate().coupling == pytest.approx(0.02, abs=1e-9)


def test_persistent_flips_only_after_a_window_of_agreeing_audits() -> None:
    from actsync_ros.monitor.accumulate import Persistent

    weak = Persistent(hold_s=10.0)
    # one low reading among high ones (a foreign state topic's first audits): no flip
    for t, low in ((30, False), (32, True), (34, False), (36, False)):
        assert weak.update(low, float(t)) is False
    for t in range(40, 50, 2):
        assert weak.update(True, float(t)) is False       # low, but not for 10 s yet
    assert weak.update(True, 50.0) is True
    assert weak.update(False, 52.0) is True               # one high reading does not end it
    assert weak.update(True, 54.0) is True
    weak.pause()                                          # too little evidence: start over
    assert weak.update(False, 56.0) is True and weak.update(False, 66.0) is False
    # stamps that went back (a loop) start the count again
    w = Persistent(hold_s=10.0)
    assert w.update(True, 100.0) is False and w.update(True, 5.0) is False
    assert w.update(True, 14.0) is False and w.update(True, 15.0) is True


def test_a_curve_falling_to_the_edge_is_no_shift_but_a_dip_inside_is() -> None:
    from actsync_ros.monitor.config import parse_parameters
    from actsync_ros.monitor.session import _evidence_decision

    mon = parse_parameters({"sessions": ["s"], "s.state_topic": "/a", "s.command_topic": "/b",
                            "s.state_type": "geometry_msgs/msg/PoseStamped",
                            "s.command_type": "geometry_msgs/msg/TwistStamped",
                            "s.control_period_s": 0.05})
    # a foreign state topic: the loss keeps falling toward +4, a third of aligned's there
    slope = EvidenceAccumulator(120.0)
    _feed(slope, [[2.0 - 0.2 * (r + 4) for r in SHIFTS]] * 20)
    edge = slope.estimate()
    assert edge.shift == 4 and edge.on_edge and edge.against(0) > mon.evidence_tau
    assert _evidence_decision(edge, mon, None) == "abstain"
    # the same depth below aligned at +3, inside the range: a shift to repair
    dip = EvidenceAccumulator(120.0)
    _feed(dip, [[1.0 if r == 3 else 2.0 for r in SHIFTS]] * 20)
    inside = dip.estimate()
    assert inside.shift == 3 and not inside.on_edge
    assert _evidence_decision(inside, mon, None) == "repair"


def test_persistent_flips_at_once_on_a_clear_observation() -> None:
    from actsync_ros.monitor.accumulate import Persistent

    # white-noise commands: the coupling far under the threshold is a WARN at once
    clear = Persistent(hold_s=10.0)
    assert clear.update(True, 30.0, at_once=True) is True
    assert clear.update(False, 32.0) is True                # leaving still takes 10 s
