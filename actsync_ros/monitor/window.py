"""One session's sliding window -> a corpus of contiguous blocks on the command grid.

Pure numpy (no rclpy), so the benchmark and the tests can drive it directly. The grid is the
bag reader's (``io.grid``): the action a_j is the command stamped t_j (dropped ticks filled by
holding), the state s_j the state stream interpolated at t_j, the next state at the next grid
point. Silences longer than ``gap_factor`` periods in either stream split the window; each run
is cut into blocks of ``block_steps`` control steps (the remainder joins the last block) that
serve as the pseudo-episodes the audit's demo-level held-out split needs.

When the state stream is sampled at least twice per control period (median interval), the
episodes also carry ``substates``: the state at ``j / n_sub`` of a period after each grid
point, taken in the same pass (column 0 is ``states``; ``io.grid.grid_episodes``, the bag
reader's path), so the audit can search the latency below one frame. This happens only when a
window is audited, never in the subscription callbacks. Without that finer grid the state is
sampled from the rows the sampler reads (:func:`rows_read`): the same numbers from a tenth of
a 1 kHz window.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..core import Corpus
from ..io.grid import (SUBFRAME_MAX_ROWS, SUBFRAME_N, GridPolicy, GridStream, grid_episodes,
                       median_period, plan_grid)
from ..io.resample import clean_stream

__all__ = ["WindowCorpus", "window_corpus", "rows_read", "STATE_KEY"]

FloatArray = NDArray[np.float64]
STATE_KEY = "state"


class WindowCorpus(NamedTuple):
    corpus: Corpus | None      # None when the window holds fewer than ``min_blocks`` blocks
    period_s: float | None     # the control period used
    n_steps: int               # control steps in the usable blocks
    n_blocks: int
    reason: str                # why there is no corpus (empty when there is one)
    n_sub: int = 1             # sub-steps of the episodes' substates (1: none)


def _clean(t: FloatArray, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The node's buffers already hold finite rows with increasing stamps: check that in one
    vectorised pass and fall back to ``clean_stream`` only when it does not hold."""
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64).reshape(len(t), -1)
    if np.all(np.diff(t) > 0) and np.isfinite(t).all() and np.isfinite(x).all():
        return t, x
    t, x, _ = clean_stream(t, x)
    return t, x


def rows_read(t: FloatArray, x: FloatArray, times: FloatArray
              ) -> tuple[FloatArray, FloatArray]:
    """The rows of a clean stream that sampling it at sorted ``times`` reads (``Sampler``,
    no finer grid): the two around each time and the stream's first and last. The sampler
    gives the same values and coverage from these as from every row (each time is
    interpolated between the same two samples, the silence test sees the same interval),
    so a 1 kHz state window is sampled at a 50 Hz grid from a tenth of its rows."""
    n = len(t)
    if n < 3 or n <= 2 * len(times) + 2:
        return t, x
    at = np.clip(np.searchsorted(t, times, side="left"), 1, n - 1)
    keep = np.zeros(n, dtype=bool)
    keep[at] = True
    keep[at - 1] = True
    keep[0] = keep[-1] = True
    return t[keep], x[keep]


def window_corpus(t_state: FloatArray, x_state: FloatArray, t_cmd: FloatArray,
                  x_cmd: FloatArray, *, period_s: float = 0.0, block_steps: int = 60,
                  min_blocks: int = 4, gap_factor: float = 3.0, session: str = "default",
                  min_run_steps: int = 0, n_sub: int = SUBFRAME_N,
                  max_sub_rows: int = SUBFRAME_MAX_ROWS) -> WindowCorpus:
    """Resample one session's window onto its command grid and cut it into blocks.

    ``period_s`` 0 infers the control period from the median command interval. The remainder
    of a run is merged into its last block; a run shorter than ``block_steps`` (say one
    teleoperation episode between pauses) is a block of its own when it has at least
    ``min_run_steps`` steps (default: ``block_steps``), else it is dropped. With a state
    stream at least twice as fast as the commands, the episodes get ``substates`` on
    ``n_sub`` sub-steps per period (1: none), unless that grid would exceed
    ``max_sub_rows`` rows.
    """
    if len(t_state) < 2 or len(t_cmd) < 2:
        return WindowCorpus(None, period_s or None, 0, 0, "not enough messages yet")
    t_s, x_s = _clean(t_state, x_state)
    t_c, x_c = _clean(t_cmd, x_cmd)
    period = float(period_s) if period_s > 0 else median_period(t_c)
    if period is None or len(t_s) < 2 or len(t_c) < 2:
        return WindowCorpus(None, period, 0, 0, "not enough messages yet")
    # the bag reader's path, with the live window's blocks: every run cut into blocks
    policy = GridPolicy(gap_factor * period, block_steps, min_run_steps or block_steps,
                        fixed_blocks=True)
    plan = plan_grid(t_c, x_c, period, policy)
    if n_sub > 1:        # the finer grid reads every row, and needs the state's rate
        state = GridStream(STATE_KEY, [(t_s, x_s)], period=median_period(t_s))
    else:
        state = GridStream(STATE_KEY, [rows_read(t_s, x_s, plan.times)])
    got = grid_episodes(plan, policy, [state], session, f"{session}/", n_sub, max_sub_rows)
    episodes = got.episodes
    n_steps = sum(sp.stop - sp.start for sp in got.spans)
    fine = got.subframe.skipped is None
    if len(episodes) < min_blocks:
        return WindowCorpus(None, period, n_steps, len(episodes),
                            f"collecting data: {len(episodes)} of {min_blocks} blocks of "
                            f"{block_steps} steps", n_sub if fine else 1)
    corpus = Corpus(tuple(episodes), (STATE_KEY,), period, (f"live:{session}",))
    return WindowCorpus(corpus, period, n_steps, len(episodes), "", n_sub if fine else 1)
