"""An audit's latency estimate as a session's values and as a status shows them: the sub-frame
shift, the latency in milliseconds, the interval, the stability and the per-channel shifts,
each rounded to what it can mean (on real audits of small synthetic corpora)."""
from __future__ import annotations

import dataclasses
import re

import pytest

from actsync_ros.core import AuditReport, Corpus, Episode, audit, label_shift
from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.monitor.values import (UNKNOWN, fmt, latency_ms, optional_values,
                                        report_values)

from ..builders import target_episodes

PERIOD = 0.05
TWO_DECIMALS = r"-?\d+(\.\d{1,2})?"


def _session_values(report: AuditReport) -> dict[str, str]:
    """The values a session has after this audit: what the report gives, the integer shift and
    the control period (as ``SessionMonitor`` writes them)."""
    return {"shift_frames": str(report.shift), "period_s": str(report.period_s),
            **report_values(report)}


@pytest.fixture(scope="module")
def lagged() -> AuditReport:
    """Commands logged 2 frames late: the repair shift is -2."""
    return audit(label_shift(synthetic_corpus(30, seed=1), 2))


@pytest.fixture(scope="module")
def channelled() -> AuditReport:
    """Absolute joint targets named so that two channels form: the arm joints in time, the
    gripper's targets logged 2 frames late."""
    eps = []
    for i, (s, a) in enumerate(zip(*target_episodes(30, (100, 140), seed=0))):
        a = a.copy()
        a[:-2, 2] = a[2:, 2]
        eps.append(Episode({"q": s[:-2]}, a[:-2], f"ep{i}"))
    names = ("shoulder", "elbow", "gripper")
    return audit(Corpus(tuple(eps), ("q",), PERIOD, ("synthetic",),
                        {"state_names": names, "action_names": names}))


def test_the_sub_frame_shift_is_shown_to_a_hundredth_of_a_frame(lagged: AuditReport) -> None:
    assert lagged.shift == -2 and lagged.shift_subframe is not None
    values = _session_values(lagged)
    assert float(values["shift_subframe"]) == lagged.shift_subframe   # full precision kept
    shown = optional_values(values)
    assert re.fullmatch(TWO_DECIMALS, shown["shift_subframe"])
    assert float(shown["shift_subframe"]) == round(lagged.shift_subframe, 2)
    assert abs(float(shown["shift_subframe"]) - lagged.shift) < 0.6


def test_latency_is_the_sub_frame_shift_times_the_period_to_a_tenth_of_a_ms(
        lagged: AuditReport) -> None:
    assert lagged.shift_subframe is not None
    ms = latency_ms(_session_values(lagged))
    assert re.fullmatch(r"-?\d+(\.\d)?", ms)
    assert float(ms) == round(lagged.shift_subframe * PERIOD * 1000.0, 1)
    assert abs(float(ms) - lagged.shift * PERIOD * 1000.0) < 0.6 * PERIOD * 1000.0


def test_without_a_period_there_is_no_latency_but_still_a_sub_frame_shift() -> None:
    report = audit(dataclasses.replace(label_shift(synthetic_corpus(30, seed=1), 2),
                                       period_s=None))
    values = _session_values(report)
    assert report.period_s is None and latency_ms(values) == UNKNOWN
    assert "shift_subframe" in optional_values(values)


def test_without_a_sub_frame_estimate_the_latency_is_the_integer_shift() -> None:
    assert latency_ms({"shift_frames": "-3", "period_s": "0.05"}) == "-150"
    assert latency_ms({"shift_frames": "n/a", "period_s": "0.05"}) == UNKNOWN


def test_interval_and_stability_are_rounded(lagged: AuditReport) -> None:
    assert lagged.shift_interval is not None and lagged.stability is not None
    shown = optional_values(_session_values(lagged))
    lo, hi = shown["shift_interval"].split("..")
    assert re.fullmatch(TWO_DECIMALS, lo) and re.fullmatch(TWO_DECIMALS, hi)
    assert (float(lo), float(hi)) == (round(lagged.shift_interval[0], 2),
                                      round(lagged.shift_interval[1], 2))
    assert float(lo) <= float(shown["shift_subframe"]) <= float(hi)
    assert shown["stability"] == fmt(lagged.stability, 2)
    assert 0.0 <= float(shown["stability"]) <= 1.0


def test_a_report_without_channels_adds_no_channel_keys(lagged: AuditReport) -> None:
    assert not lagged.channels
    shown = optional_values(_session_values(lagged))
    assert list(shown) == ["shift_subframe", "shift_interval", "stability"]


def test_each_channel_gets_its_shift_latency_confidence_and_decision(
        channelled: AuditReport) -> None:
    ch = {c["name"]: c for c in channelled.channels}
    assert (ch["arms"]["shift"], ch["gripper"]["shift"]) == (0, -2)
    shown = optional_values(_session_values(channelled))
    names = list(dict.fromkeys(k.split(".")[1] for k in shown if k.startswith("channel.")))
    assert names == ["arms", "gripper"]                  # in the report's order
    for name, c in ch.items():
        p = f"channel.{name}."
        assert shown[p + "shift"] == str(c["shift"])
        assert shown[p + "confidence"] == fmt(c["confidence"], 3)
        assert shown[p + "decision"] == c["decision"]
        frames = c["shift"] if c.get("shift_subframe") is None else c["shift_subframe"]
        assert shown[p + "latency_ms"] == fmt(frames * PERIOD * 1000.0, 1)
        if c.get("shift_subframe") is not None:
            assert shown[p + "shift_subframe"] == fmt(c["shift_subframe"], 2)
            assert abs(c["shift_subframe"] - c["shift"]) < 0.6
    assert shown["channel.gripper.latency_ms"].startswith("-")


def test_a_channel_name_is_safe_inside_a_key(channelled: AuditReport) -> None:
    c = dict(channelled.channels[1], name="left hand.v2")
    odd = dataclasses.replace(channelled, channels=(c,))
    assert "channel.left_hand_v2.shift" in report_values(odd)


def test_segments_are_counted_in_the_values(lagged: AuditReport) -> None:
    values = report_values(lagged)
    assert values["segments"] == "1" and "segment_shifts" not in values
