"""Episode assembly: the decoded streams on the command grid (``io.grid.grid_episodes``, the
path the live window takes too), cut into episodes, with the bag record that says what was
kept, dropped and why (typed here, a JSON object only in ``corpus.meta``)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ...core.channels import channel_kind, format_dims
from ...core.corpus import Corpus, Episode
from ...core.joints import named_corpus
from ..errors import ReaderError
from ..grid import (Cleaner, GridEpisodes, GridPolicy, GridStream, Subframe, grid_episodes,
                    hold_last, median_period, nearest, plan_grid)
from .config import SIM_STATE_KEY, BagConfig
from .streams import _ROLES_SAMPLED, StreamTally, _Cleaned, _clean, _Sink, _TfSink

__all__ = ["assemble"]


class _Unusable(Exception):
    """The bag was read fine but holds nothing the audit can use (the reason)."""


def _usable(path: Path, sink: _Sink, tally: StreamTally, need: int, what: str) -> None:
    """Malformed messages only (every one has an empty or mismatched field): bad input;
    too few usable messages: nothing usable (the audit abstains)."""
    n = tally.received
    if n and tally.malformed == n:
        raise ReaderError(f"{path}: all {n} message(s) on {what} topic {sink.topic} have an "
                          f"empty or inconsistent {sink.used_field or 'value'} field "
                          f"({sink.msgtype}); choose another topic or field")
    if tally.kept < need:
        dropped = tally.dropped()
        raise _Unusable(f"{what} topic {sink.topic} has {tally.kept} usable message(s) "
                        f"of {n}" + (f" ({', '.join(dropped)})" if dropped else "")
                        + f"; at least {need} are needed")


#: the shortest command period taken as a control rate (1 MHz); closer stamps are not one
MIN_PERIOD_S = 1e-6
#: at most this many commands may be filled in per command received (dropped ticks)
MAX_FILL_RATIO = 4


class _LowRate(NamedTuple):
    """The streams cleaned in memory, one per role (the sampled ones are read block-wise)."""

    action: _Cleaned
    gripper: _Cleaned | None
    sim_state: _Cleaned | None
    marker: _Cleaned | None

    @classmethod
    def of(cls, sinks: Sequence[_Sink]) -> _LowRate:
        by_role = {s.role: _clean(s) for s in sinks if s.role not in _ROLES_SAMPLED}
        return cls(by_role["action"], by_role.get("gripper"), by_role.get("sim_state"),
                   by_role.get("marker"))

    def tally(self, role: str) -> StreamTally:
        cleaned: _Cleaned | None = getattr(self, role)
        assert cleaned is not None, role
        return cleaned.tally


@dataclass(frozen=True)
class _GridStats:
    """How the commands became episodes (the bag record's grid fields)."""

    period_s: float
    n_commands: int
    commands_filled: int
    steps_uncovered: int
    steps_dropped_short: int
    min_steps: int
    block_steps: int
    subframe: Subframe


def _subframe_json(sf: Subframe | None, cfg: BagConfig, period: float | None
                   ) -> dict[str, Any]:
    """The record's ``subframe``: the finer grid's rates, size, and why there is none."""
    if sf is None or period is None:
        return {"n_sub": cfg.subframe_n, "state_rate_hz": None, "command_rate_hz": None,
                "rows": 0, "max_rows": cfg.subframe_max_rows, "held": 0,
                "skipped": "the commands are not usable"}
    return {"n_sub": sf.n_sub,
            "state_rate_hz": None if sf.state_period is None
            else round(1.0 / sf.state_period, 3),
            "command_rate_hz": round(1.0 / period, 3), "rows": sf.rows,
            "max_rows": sf.max_rows, "held": sf.held if sf.skipped is None else 0,
            "skipped": sf.skipped}


def assemble(path: Path, cfg: BagConfig, sinks: list[_Sink], env_args: dict[str, Any] | None,
             session: str | None, decoding: dict[str, Any]) -> Corpus:
    low = _LowRate.of(sinks)
    sampled: dict[str, StreamTally] = {}
    name = session or cfg.session or path.stem or path.name
    state_sinks = [s for s in sinks if s.role == "state"]
    stats: _GridStats | None = None
    reason: str | None = None
    try:
        episodes, stats = _episodes(path, cfg, sinks, low, sampled, name)
    except _Unusable as why:
        episodes, reason = [], str(why)
    streams: dict[str, dict[str, int]] = {}
    for s in sinks:
        if s.role == "marker":
            continue
        if s.role in _ROLES_SAMPLED:
            if s.key not in sampled:  # not sampled (the commands were unusable): counts only
                cl = Cleaner()
                kept = sum(len(cl(t, x, copy=False)[0]) for t, x in s.buf.blocks())
                sampled[s.key] = StreamTally.of(s, cl.counts, kept)
            streams[s.topic] = asdict(sampled[s.key])
        else:
            streams[s.topic] = asdict(low.tally(s.role))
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
    tf = {s.key: s.info for s in sinks if isinstance(s, _TfSink) and s.info}
    if tf:
        record["tf"] = tf
    if stats is not None:
        record.update({**{k: v for k, v in asdict(stats).items() if k != "subframe"},
                       "subframe": _subframe_json(stats.subframe, cfg, stats.period_s)})
        if not episodes:
            reason = (f"no episode of at least {stats.min_steps} steps where the state "
                      f"topics cover the commands ({stats.n_commands} usable "
                      f"commands, {stats.steps_dropped_short} steps in shorter "
                      f"runs, {stats.steps_uncovered} not covered; check the "
                      f"topics, gap_s and min_steps)")
    if reason is not None:
        record["reason"] = reason
    record.setdefault("subframe", _subframe_json(None, cfg, None))
    record["n_episodes"] = len(episodes)
    meta: dict[str, Any] = {"bags": [record]}
    if not episodes:
        meta["unusable"] = [f"{path}: {record['reason']}"]
    if env_args is not None:
        meta["env_args"] = env_args
    keys = tuple(s.key for s in state_sinks)
    corpus = _named(Corpus(tuple(episodes), keys, None if stats is None else stats.period_s,
                           (str(path),), meta), sinks)
    hint = _channels_hint(sinks, low, corpus.episodes, keys)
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


def _channels_hint(sinks: list[_Sink], low: _LowRate, episodes: Sequence[Episode],
                   keys: tuple[str, ...]) -> str | None:
    """With a gripper topic, one channel per command topic (``core/channels.py``): the
    command's dims against the state features, the gripper's against the observed features
    whose name says gripper (else the state features too)."""
    grip = next((s for s in sinks if s.role == "gripper"), None)
    if grip is None or not episodes or low.gripper is None:
        return None
    act = next(s for s in sinks if s.role == "action")
    total = int(episodes[0].actions.shape[1])
    gx = np.asarray(low.gripper.x)
    g_width = int(gx.shape[1]) if gx.ndim == 2 else 1
    if not 0 < g_width < total:
        return None
    g_keys = [s.key for s in sinks if s.role in _ROLES_SAMPLED and channel_kind(s.key)]
    g_name = grip.topic if channel_kind(grip.topic) else f"gripper {grip.topic}"
    cmd = total - g_width
    return (f"{act.topic}={format_dims(range(cmd))}:{','.join(keys)};"
            f"{g_name}={format_dims(range(cmd, total))}:{','.join(g_keys or keys)}")


def _episodes(path: Path, cfg: BagConfig, sinks: list[_Sink], low: _LowRate,
              sampled: dict[str, StreamTally], name: str) -> tuple[list[Episode], _GridStats]:
    """The episodes on the command grid and their counts; _Unusable when there is too little
    data, ReaderError when the data are malformed. State and observation streams are sampled
    block by block by ``grid_episodes`` (their counts land in ``sampled``), the state ones
    on the finer grid (``Episode.substates``) where their rate allows.

    A fine sample the stream does not cover (in practice an offset of an episode's last row,
    the state after its final action, that reaches into a silence or past the end of the
    stream) repeats the last state sample before it, never an interpolation across the
    silence; such samples are counted in ``subframe.held``."""
    act_sink = next(s for s in sinks if s.role == "action")
    cmd = low.action
    _usable(path, act_sink, cmd.tally, 2, "command")
    period = median_period(cmd.t)
    if period is None or not round(period, 6) >= MIN_PERIOD_S:
        raise ReaderError(f"{path}: commands on {act_sink.topic} are stamped less than "
                          f"{MIN_PERIOD_S:g} s apart (median); these stamps are not a control "
                          f"rate: check the header stamps or set bags.use_log_time")
    period = round(period, 6)
    actions = cmd.x
    grip = next((s for s in sinks if s.role == "gripper"), None)
    if grip is not None and low.gripper is not None:
        _usable(path, grip, low.gripper.tally, 1, "gripper")
        actions = np.concatenate([actions, hold_last(low.gripper.t, low.gripper.x, cmd.t)],
                                 axis=1)
    # in steps, but never shorter than the durations: at 1 kHz, 20 steps are 20 ms
    policy = GridPolicy(cfg.gap_s, max(cfg.block_steps, int(round(cfg.block_s / period))),
                        max(cfg.min_steps, int(np.ceil(cfg.min_s / period - 1e-9))),
                        fixed_blocks=cfg.fixed_blocks)
    try:
        plan = plan_grid(cmd.t, actions, period, policy,
                         None if low.marker is None else low.marker.t, MAX_FILL_RATIO)
    except ReaderError as err:
        raise ReaderError(f"{path}: commands on {act_sink.topic} {err}") from err
    sim = low.sim_state
    usable = sim_idx = None
    if sim is not None and sim.tally.kept >= 1:
        sim_idx, dist = nearest(sim.t, plan.times)
        usable = dist <= 0.5 * period + 1e-9
    grid_sinks = [s for s in sinks if s.role in _ROLES_SAMPLED]
    got = grid_episodes(plan, policy,
                        [GridStream(s.key, s.buf.blocks(), s.role == "state")
                         for s in grid_sinks],
                        name, "episode_", cfg.subframe_n, cfg.subframe_max_rows, usable,
                        [s.topic for s in grid_sinks if s.role == "state"])
    for s in grid_sinks:
        st = got.streams[s.key]
        sampled[s.key] = StreamTally.of(s, st.counts, st.sampler.kept)
    for s in grid_sinks:
        _usable(path, s, sampled[s.key], 2, "state" if s.role == "state" else "observation")
    sim_sink = next((s for s in sinks if s.role == "sim_state"), None)
    if sim is not None and sim_sink is not None:
        _usable(path, sim_sink, sim.tally, 1, "simulator state")
    _check_finite(path, grid_sinks, got)
    episodes = got.episodes
    if sim is not None and sim_idx is not None:
        episodes = [replace(ep, states={**ep.states, SIM_STATE_KEY: sim.x[sim_idx[
            plan.segments[sp.segment].offset + sp.start:
            plan.segments[sp.segment].offset + sp.stop + 1]]})
            for ep, sp in zip(episodes, got.spans)]
    return episodes, _GridStats(period, len(cmd.t), plan.filled, got.uncovered, got.short,
                                policy.min_steps, policy.block_steps, got.subframe)


def _check_finite(path: Path, sinks: Sequence[_Sink], got: GridEpisodes) -> None:
    """Finite values whose differences overflow (|x| near the float64 limit) cannot be
    interpolated and are refused rather than passed on as inf/NaN. Every episode's rows are
    taken from its stream's sampled values: only a stream with a non-finite value there is
    checked episode by episode."""
    suspect = []
    for s in sinks:
        st = got.streams[s.key]
        whole = st.sampler.values if st.subgrid is None else st.subgrid.values
        if whole is None or not np.isfinite(whole).all():
            suspect.append(s)
    if not suspect:
        return
    for ep in got.episodes:
        for s in suspect:
            rows = (ep.substates or {}).get(s.key, ep.states[s.key])
            if not np.isfinite(rows).all():
                raise ReaderError(f"{path}: values on {s.topic} are too large to interpolate "
                                  f"(|x| up to {got.streams[s.key].sampler.max_abs:.3g}); "
                                  f"check the {s.used_field} field")
