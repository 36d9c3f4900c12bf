"""ROS 2 bags (sqlite3 or MCAP storage), bare ``.mcap`` files and ROS 1 ``.bag`` files read into
a Corpus: the state streams resampled onto the command grid, episodes split at silences.

- :mod:`.config`: the ``bags:`` settings (:class:`BagConfig`, :class:`Stream`);
- :mod:`.containers`: the back ends behind one open-bag interface (:func:`open_bag`);
- :mod:`.streams`: decoding sinks and the growing, spilling buffers they fill;
- :mod:`.select`: which topics become which stream;
- :mod:`.assembly`: the streams on the command grid, cut into episodes, and the bag record;
- :mod:`.reader`: :func:`read_bag`, the one pass that ties them together.
"""
from __future__ import annotations

from .config import RECORDING_TOPIC, SIM_STATE_KEY, BagConfig, Stream
from .containers import BACKENDS, OpenBag, bag_topics, open_bag, read_errors
from .reader import read_bag
from .streams import _Growing

__all__ = ["BagConfig", "Stream", "BACKENDS", "OpenBag", "read_bag", "open_bag", "bag_topics",
           "read_errors", "SIM_STATE_KEY", "RECORDING_TOPIC", "_Growing"]
