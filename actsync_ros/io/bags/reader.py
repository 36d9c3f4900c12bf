"""``read_bag``: one pass over the needed topics of a bag into a Corpus.

Each message is decoded in batches, its few floats copied into growing arrays and the message
dropped, so memory grows with the number of floats kept, not with the size of the bag."""
from __future__ import annotations

import gc
import sys
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ...core.corpus import Corpus
from ...core.errors import ConfigError
from ..bag_sources import NotFast
from ..errors import ReaderError
from ..msgtypes import fell_back
from ..rawdecode import BatchDecoder
from .assembly import assemble
from .config import BagConfig, Stream
from .containers import OpenBag, _why, open_bag, read_errors
from .select import _recorded_config, _recording_defaults, _sinks
from .streams import _Sink

__all__ = ["read_bag"]


def read_bag(path: Path | str, state_topic: str | None = None,
             action_topic: str | None = None, session: str | None = None,
             config: Mapping[str, Any] | BagConfig | None = None,
             decode: str = "batch", progress: bool = True) -> Corpus:
    """Read one bag (any supported container) into a Corpus.

    ``state_topic`` may name several topics separated by commas and each may carry a field
    (``/joint_states:velocity``); these and ``action_topic`` override ``config``. Cleaning
    counts, time sources and rates go in ``corpus.meta["bags"]`` (one record per bag).
    ``decode="rosbags"`` reads every message through rosbags' reader and deserializer one
    by one: the reference the batch decoder is tested against (same result, slower)."""
    if decode not in ("batch", "rosbags"):
        raise ConfigError(f"decode: expected batch or rosbags, got {decode!r}")
    path = Path(path)
    with open_bag(path) as bag:
        topics = bag.topics()
        rec_cfg, env_args = _recording_defaults(bag, topics)
        cfg = _recorded_config(bag, rec_cfg)
        cfg = config if isinstance(config, BagConfig) else BagConfig.from_mapping(config, cfg)
        if state_topic:
            cfg = replace(cfg, state=tuple(Stream.parse(s, "--state-topic")
                                           for s in state_topic.split(",") if s))
        if action_topic:
            cfg = replace(cfg, action=Stream.parse(action_topic, "--action-topic"))
        sinks = _sinks(cfg, topics, path, bag.typestore)
        try:
            _fill(bag, sinks, path, reference=decode == "rosbags", progress=progress)
            for s in sinks:
                s.finish(path)
            _velocity_commands(bag, sinks)
        except BaseException:
            for s in sinks:
                s.buf.close()
            raise
    for s in sinks:  # the bag's index lists messages its data do not hold
        listed = topics[s.topic][1]
        if listed > 0 and s.buf.received == 0:
            raise ReaderError(f"{path}: the bag lists {listed} message(s) on {s.topic} "
                              f"({topics[s.topic][0]}) but none could be read: its index and "
                              f"its data disagree (a damaged or edited bag)")
    try:
        # how the messages were decoded: in batches, and how many needed rosbags one by one
        return assemble(path, cfg, sinks, env_args, session,
                         {"decoder": decode, "decoded_one_by_one": bag.decoded_one_by_one})
    finally:
        for s in sinks:
            s.buf.close()

def _velocity_commands(bag: OpenBag, sinks: list[_Sink]) -> None:
    """A command field with a fallback (JointState ``position``, else ``velocity``) is a
    velocity command when its first message has no positions but velocities."""
    for s in sinks:
        if s.role == "action" and s.fld.fallback and s.buf.received:
            for _, _, msg in bag.messages([s.topic]):
                s.velocity = fell_back(msg, s.fld)
                break


@dataclass
class _ReadTally:
    """Bytes read so far (for the progress bar) and messages rosbags had to decode."""

    bytes: int = 0
    one_by_one: int = 0


def _fill(bag: OpenBag, sinks: list[_Sink], path: Path, reference: bool = False,
          progress: bool = True) -> None:
    """Every wanted topic's messages decoded into its sinks: the container's fast path where
    there is one, else rosbags' reader (either way the same values, in the same order)."""
    from tqdm import tqdm

    by_topic: dict[str, list[_Sink]] = {}
    for s in sinks:
        for t in (s.topic, *s.extra_topics):
            by_topic.setdefault(t, []).append(s)
    topics = bag.topics()
    total = sum(topics[t][1] for t in by_topic)
    origin = bag.start_ns
    errors = read_errors()
    shared: dict[tuple[str, str, bool], dict[str, Any]] = {}
    for s in sinks:  # a marker of a type without header only needs its log times
        if s.role != "marker" or s.header:
            # sinks of one topic (a controller state's feedback and reference) group each
            # batch once
            memo = shared.setdefault((s.topic, s.msgtype, s.header), {})
            s.decoder = BatchDecoder(bag.typestore, s.msgtype, s.fld, bag.backend.ros1,
                                     s.header, errors, one_by_one=reference, shared=memo)
    # messages against the index's count, their rate, and the bytes read so far; shown only
    # on a terminal and only once a read has taken two seconds
    bar = tqdm(total=total, unit="msg", unit_scale=True, desc=f"reading {path.name}",
               file=sys.stderr, disable=None if progress else True, mininterval=0.5,
               delay=2.0, leave=False)
    tally = _ReadTally()

    def drain(fast: bool) -> None:
        for batch in bag.batches(list(by_topic), fast=fast):
            for s in by_topic[batch.topic]:
                tally.one_by_one += s.add(batch, origin)
            tally.bytes += int(batch.sizes.sum())
            bar.set_postfix_str(f"{tally.bytes / 1e6:.0f} MB", refresh=False)
            bar.update(len(batch.log_ns))

    # the sqlite3 and generic paths hold a batch of row tuples at a time: with the cycle
    # collector running, each new batch makes it rescan the live ones (slower than linear)
    gc_was = gc.isenabled()
    gc.disable()
    try:
        try:
            try:
                drain(not reference)
            except NotFast:
                for s in sinks:  # start again on the generic path
                    s.reset()
                tally.bytes = tally.one_by_one = 0
                bar.reset()
                drain(False)
        except errors as err:
            raise ReaderError(f"{path}: cannot read {bag.backend.what} ({_why(err)}); "
                              f"is it truncated or corrupt?") from err
    except ReaderError as err:
        if str(err).startswith(str(path)):
            raise
        raise ReaderError(f"{path}: {err}") from err
    finally:
        bar.close()
        if gc_was:
            gc.enable()
    bag.decoded_one_by_one = tally.one_by_one

