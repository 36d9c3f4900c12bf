"""Episode assembly: the decoded streams on the command grid (``io.grid``), cut into episodes,
with the bag record that says what was kept, dropped and why."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...core.channels import channel_kind, format_dims
from ...core.corpus import Corpus, Episode
from ...core.joints import named_corpus
from ..errors import ReaderError
from ..grid import (Cleaner, EpisodeSpan, GridPlan, GridPolicy, Sampler, Subgrid,
                    cut_blocks, fast_enough, grid_rows, hold_last, nearest, plan_grid,
                    sample_all, sample_subgrid, span_rows, subgrid_rows)
from ..resample import median_period
from .config import SIM_STATE_KEY, BagConfig
from .streams import _ROLES_SAMPLED, _Cleaned, _clean, _counts, _Sink, _TfSink

__all__ = ["assemble"]

FloatArray = NDArray[np.float64]


class _Unusable(Exception):
    """The bag was read fine but holds nothing the audit can use (the reason)."""


def _usable(path: Path, sink: _Sink, counts: Mapping[str, int], need: int, what: str) -> None:
    """Malformed messages only (every one has an empty or mismatched field): bad input;
    too few usable messages: nothing usable (the audit abstains)."""
    n = counts["received"]
    if n and counts["malformed"] == n:
        raise ReaderError(f"{path}: all {n} message(s) on {what} topic {sink.topic} have an "
                          f"empty or inconsistent {sink.used_field or 'value'} field "
                          f"({sink.msgtype}); choose another topic or field")
    if counts["kept"] < need:
        dropped = [f"{v} {k.replace('_', '-')}" for k, v in counts.items()
                   if k in ("non_finite", "out_of_order", "duplicates", "malformed") and v]
        raise _Unusable(f"{what} topic {sink.topic} has {counts['kept']} usable message(s) "
                        f"of {n}" + (f" ({', '.join(dropped)})" if dropped else "")
                        + f"; at least {need} are needed")


#: the shortest command period taken as a control rate (1 MHz); closer stamps are not one
MIN_PERIOD_S = 1e-6
#: at most this many commands may be filled in per command received (dropped ticks)
MAX_FILL_RATIO = 4


def assemble(path: Path, cfg: BagConfig, sinks: list[_Sink], env_args: dict[str, Any] | None,
              session: str | None, decoding: dict[str, Any]) -> Corpus:
    small = {s.role + ":" + s.key: _clean(s) for s in sinks if s.role not in _ROLES_SAMPLED}
    sampled: dict[str, tuple[Sampler | None, dict[str, int]]] = {}
    name = session or cfg.session or path.stem or path.name
    state_sinks = [s for s in sinks if s.role == "state"]
    try:
        episodes, stats = _episodes(path, cfg, sinks, small, sampled, name)
    except _Unusable as why:
        episodes, stats = [], {"reason": str(why)}
    streams: dict[str, dict[str, int]] = {}
    for s in sinks:
        if s.role == "marker":
            continue
        if s.role in _ROLES_SAMPLED:
            if s.key not in sampled:  # not sampled (the commands were unusable): counts only
                cl = Cleaner()
                kept = sum(len(cl(t, x)[0]) for t, x in s.buf.blocks())
                sampled[s.key] = (None, _counts(s, cl.counts, kept))
            streams[s.topic] = sampled[s.key][1]
        else:
            streams[s.topic] = small[s.role + ":" + s.key].counts
    record: dict[str, Any] = {
        "input": str(path),
        "session": name,
        "state_topics": [s.topic for s in state_sinks],
        "state_features": {s.key: {"topic": s.topic, "field": s.used_field,
                                   "type": s.msgtype} for s in sinks
                           if s.role in _ROLES_SAMPLED},
        "action_topic": next(s.topic for s in sinks if s.role == "action"),
        "gripper_topic": next((s.topic for s in sinks if s.role == "gripper"), None),
        "time_source": {s.topic: _time_source(s) for s in sinks if s.role != "marker"},
        "streams": streams,
        "decoding": decoding,
    }
    if not episodes and "reason" not in stats:
        stats["reason"] = (f"no episode of at least {stats.get('min_steps', cfg.min_steps)} "
                           f"steps where the state "
                           f"topics cover the commands ({stats.get('n_commands', 0)} usable "
                           f"commands, {stats.get('steps_dropped_short', 0)} steps in shorter "
                           f"runs, {stats.get('steps_uncovered', 0)} not covered; check the "
                           f"topics, gap_s and min_steps)")
    tf = {s.key: s.info for s in sinks if isinstance(s, _TfSink) and s.info}
    if tf:
        record["tf"] = tf
    record.update(stats)
    record.setdefault("subframe", {"n_sub": cfg.subframe_n, "state_rate_hz": None,
                                   "command_rate_hz": None, "rows": 0,
                                   "max_rows": cfg.subframe_max_rows, "held": 0,
                                   "skipped": "the commands are not usable"})
    record["n_episodes"] = len(episodes)
    meta: dict[str, Any] = {"bags": [record]}
    if not episodes:
        meta["unusable"] = [f"{path}: {record['reason']}"]
    if env_args is not None:
        meta["env_args"] = env_args
    keys = tuple(s.key for s in state_sinks)
    corpus = _named(Corpus(tuple(episodes), keys, stats.get("period_s"), (str(path),), meta),
                    sinks)
    hint = _channels_hint(sinks, small, corpus.episodes, keys)
    if hint is not None:
        corpus = replace(corpus, meta={**corpus.meta, "channels": hint})
    return corpus


def _named(corpus: Corpus, sinks: list[_Sink]) -> Corpus:
    """The commands' dimensions matched by name to the first named state stream's
    (``core/joints.py``): JointState joint names, else the table's field names. The match is
    reported (``joints``) when both streams name joints."""
    act = next(s for s in sinks if s.role == "action")
    state = next((s for s in sinks if s.role == "state" and s.dim_names()), None)
    if state is None:
        return named_corpus(corpus, "", None, None, velocity=act.velocity)
    return named_corpus(corpus, state.key, act.dim_names(), state.dim_names(),
                        joints=act.joint_names and state.joint_names, velocity=act.velocity)


def _time_source(s: _Sink) -> str:
    """Where a stream's times come from: header stamps, or the bag's log time (a type
    without a header, such as an unstamped Twist, or ``use_log_time``)."""
    if isinstance(s, _TfSink):
        return "header (each transform)" if s.stamps else "log"
    if s.row_time:
        return "header + time_from_start" if s.header else "log + time_from_start"
    return "header" if s.header else "log"


def _channels_hint(sinks: list[_Sink], small: Mapping[str, _Cleaned],
                   episodes: Sequence[Episode], keys: tuple[str, ...]) -> str | None:
    """With a gripper topic, one channel per command topic (``core/channels.py``): the
    command's dims against the state features, the gripper's against the observed features
    whose name says gripper (else the state features too)."""
    grip = next((s for s in sinks if s.role == "gripper"), None)
    if grip is None or not episodes:
        return None
    act = next(s for s in sinks if s.role == "action")
    total = int(episodes[0].actions.shape[1])
    gx = np.asarray(small["gripper:gripper"].x)
    g_width = int(gx.shape[1]) if gx.ndim == 2 else 1
    if not 0 < g_width < total:
        return None
    g_keys = [s.key for s in sinks if s.role in _ROLES_SAMPLED and channel_kind(s.key)]
    g_name = grip.topic if channel_kind(grip.topic) else f"gripper {grip.topic}"
    cmd = total - g_width
    return (f"{act.topic}={format_dims(range(cmd))}:{','.join(keys)};"
            f"{g_name}={format_dims(range(cmd, total))}:{','.join(g_keys or keys)}")


def _episodes(path: Path, cfg: BagConfig, sinks: list[_Sink], cleaned: Mapping[str, _Cleaned],
              sampled: dict[str, tuple[Sampler | None, dict[str, int]]], name: str
              ) -> tuple[list[Episode], dict[str, Any]]:
    """The episodes on the command grid and their counts; _Unusable when there is too little
    data, ReaderError when the data are malformed. State streams are sampled block by block
    (their counts land in ``sampled``).

    The finer grid (``Episode.substates``): when every state stream's median sample interval
    is at most half the command period and ``commands x subframe_n x state streams`` fits in
    ``subframe_max_rows``, each state stream is sampled at ``j / subframe_n`` of a period
    after every grid point in the same single pass (the grid points are its column 0, so
    ``states`` are unchanged, bit for bit). The grid points alone decide which episodes and
    rows there are, as without it. A fine sample the stream does not cover (in practice an
    offset of an episode's last row, the state after its final action, that reaches into a
    silence or past the end of the stream) repeats the last state sample before it, never an
    interpolation across the silence; such samples are counted in ``subframe.held``. The
    record's ``subframe`` says the rates, the size, and why there is no finer grid
    (``skipped``, None when the episodes have one)."""
    act_sink = next(s for s in sinks if s.role == "action")
    cmd = cleaned["action:action"]
    _usable(path, act_sink, cmd.counts, 2, "command")
    period = median_period(cmd.t)
    if period is None or not round(period, 6) >= MIN_PERIOD_S:
        raise ReaderError(f"{path}: commands on {act_sink.topic} are stamped less than "
                          f"{MIN_PERIOD_S:g} s apart (median); these stamps are not a control "
                          f"rate: check the header stamps or set bags.use_log_time")
    period = round(period, 6)
    actions = cmd.x
    grip = next((s for s in sinks if s.role == "gripper"), None)
    if grip is not None:
        gc = cleaned["gripper:gripper"]
        _usable(path, grip, gc.counts, 1, "gripper")
        actions = np.concatenate([actions, hold_last(gc.t, gc.x, cmd.t)], axis=1)
    sim = next(((s, cleaned["sim_state:" + s.key]) for s in sinks if s.role == "sim_state"),
               None)
    marker = next((cleaned["marker:marker"] for s in sinks if s.role == "marker"), None)
    # in steps, but never shorter than the durations: at 1 kHz, 20 steps are 20 ms
    policy = GridPolicy(cfg.gap_s, max(cfg.block_steps, int(round(cfg.block_s / period))),
                        max(cfg.min_steps, int(np.ceil(cfg.min_s / period - 1e-9))),
                        fixed_blocks=cfg.fixed_blocks)
    try:
        plan = plan_grid(cmd.t, actions, period, policy,
                         None if marker is None else marker.t, MAX_FILL_RATIO)
    except ReaderError as err:
        raise ReaderError(f"{path}: commands on {act_sink.topic} {err}") from err
    usable = np.ones(len(plan.times), dtype=bool)
    samplers: list[tuple[_Sink, Sampler]] = []
    n_state = sum(s.role == "state" for s in sinks)
    fine_rows = len(plan.times) * cfg.subframe_n * n_state
    fine = cfg.subframe_n > 1 and fine_rows <= cfg.subframe_max_rows
    subgrids: dict[str, Subgrid] = {}
    for s in sinks:
        if s.role not in _ROLES_SAMPLED:
            continue
        if fine and s.role == "state":  # one pass: the grid points are its column 0
            smp, cl, subgrids[s.key] = sample_subgrid(plan.times, period, cfg.subframe_n,
                                                      s.buf.blocks(), cfg.gap_s)
            covered = subgrids[s.key].covered[:, 0]
        else:
            smp, cl = sample_all(plan.times, s.buf.blocks(), cfg.gap_s)
            covered = smp.covered
        sampled[s.key] = (smp, _counts(s, cl.counts, smp.kept))
        _usable(path, s, sampled[s.key][1], 2,
                "state" if s.role == "state" else "observation")
        usable &= covered
        samplers.append((s, smp))
    subframe = _subframe_record(cfg, period, fine_rows,
                                [(s, smp) for s, smp in samplers if s.role == "state"])
    if sim is not None:
        _usable(path, sim[0], sim[1].counts, 1, "simulator state")
        sim_idx, dist = nearest(sim[1].t, plan.times)
        usable &= dist <= 0.5 * period + 1e-9
    spans, uncovered, short = cut_blocks(plan, usable, policy)
    episodes: list[Episode] = []
    held = 0
    for span in spans:
        seg = plan.segments[span.segment]
        states, substates = _span_states(path, plan, span, samplers, subgrids)
        if subframe["skipped"] is None:
            held += sum(int((~g.covered[span_rows(plan, span)]).sum())
                        for g in subgrids.values())
        else:
            substates = None
        if sim is not None:
            at = seg.offset + span.start
            states[SIM_STATE_KEY] = sim[1].x[sim_idx[at:at + span.stop - span.start + 1]]
        episodes.append(Episode(states=states, actions=seg.actions[span.start:span.stop],
                                episode_id=f"episode_{len(episodes)}", session=name,
                                timestamps=seg.grid[span.start:span.stop].copy(),
                                substates=substates))
    if subframe["skipped"] is None:
        subframe["held"] = held
    return episodes, {"period_s": period, "n_commands": len(cmd.t),
                      "commands_filled": plan.filled, "steps_uncovered": uncovered,
                      "steps_dropped_short": short, "min_steps": policy.min_steps,
                      "block_steps": policy.block_steps, "subframe": subframe}


def _span_states(path: Path, plan: GridPlan, span: EpisodeSpan,
                 samplers: list[tuple[_Sink, Sampler]], subgrids: Mapping[str, Subgrid]
                 ) -> tuple[dict[str, FloatArray], dict[str, FloatArray] | None]:
    """One episode's states at the grid points and, where there is a finer grid, its
    substates (their column 0 is the states, bit for bit)."""
    states: dict[str, FloatArray] = {}
    substates: dict[str, FloatArray] = {}
    for s, smp in samplers:
        if s.key in subgrids:
            rows = _finite(path, s, smp, subgrid_rows(subgrids[s.key], plan, span))
            substates[s.key] = rows
            states[s.key] = np.ascontiguousarray(rows[:, 0])
        else:
            states[s.key] = _finite(path, s, smp, grid_rows(smp, plan, span))
    return states, substates or None


def _subframe_record(cfg: BagConfig, period: float, fine_rows: int,
                     samplers: Sequence[tuple[_Sink, Sampler]]) -> dict[str, Any]:
    """What the bag record says of the finer grid: the slowest state rate, the command rate,
    and why there is none (``skipped``; None when the episodes have substates)."""
    periods = {s.topic: smp.median_period for s, smp in samplers}
    known = [p for p in periods.values() if p]
    slowest = max(known) if len(known) == len(periods) and known else None
    rec: dict[str, Any] = {
        "n_sub": cfg.subframe_n,
        "state_rate_hz": None if slowest is None else round(1.0 / slowest, 3),
        "command_rate_hz": round(1.0 / period, 3),
        "rows": fine_rows, "max_rows": cfg.subframe_max_rows, "held": 0, "skipped": None}
    slow = [t for t, p in periods.items() if not fast_enough(p, period)]
    if cfg.subframe_n <= 1:
        rec["skipped"] = "bags.subframe_n is 1"
    elif slow:
        rec["skipped"] = (f"state on {', '.join(slow)} is not sampled at least twice per "
                          f"command period ({period:g} s)")
    elif fine_rows > cfg.subframe_max_rows:
        rec["skipped"] = (f"the finer grid would hold {fine_rows} rows, more than "
                          f"bags.subframe_max_rows = {cfg.subframe_max_rows}")
    return rec


def _finite(path: Path, sink: _Sink, smp: Sampler, rows: FloatArray) -> FloatArray:
    """Finite values whose differences overflow (|x| near the float64 limit) cannot be
    interpolated and are refused rather than passed on as inf/NaN."""
    if not np.isfinite(rows).all():
        raise ReaderError(f"{path}: values on {sink.topic} are too large to interpolate "
                          f"(|x| up to {smp.max_abs:.3g}); check the {sink.used_field} field")
    return rows
