"""The finer state grid (``Episode.substates``) as corpora: one per fraction of a frame, and
the fits on them that the sub-frame estimate reads (``evidence.subframe``). The in-memory
audit fits each fraction on the whole corpus; the sharded engine fits the same fractions shard
by shard, so both search the same grid."""
from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from .config import AuditConfig
from .corpus import Corpus
from .evidence import EpisodeLosses

if TYPE_CHECKING:
    from .audit import Estimate

__all__ = ["fine_width", "fine_column", "fine_fits"]


def fine_width(corpus: Corpus) -> int | None:
    """How many fractions of a frame every episode's substates hold for every state feature
    (at least 2), else None: then there is no finer grid common to the corpus."""
    keys = corpus.state_keys
    subs = [e.substates for e in corpus.episodes]
    if any(s is None or any(k not in s for k in keys) for s in subs):
        return None
    widths = {int(np.asarray(s[k]).shape[1]) for s in subs if s is not None for k in keys}
    if len(widths) != 1 or (n := widths.pop()) < 2:
        return None
    return n


def fine_column(corpus: Corpus, j: int) -> Corpus:
    """The corpus with each state re-gridded ``j / n_sub`` of a period after the grid point."""
    keys = corpus.state_keys
    return corpus.with_episodes([
        dataclasses.replace(e, states={k: np.asarray(e.substates[k])[:, j] for k in keys},
                            substates=None, timestamps=None)
        for e in corpus.episodes if e.substates is not None])


def fine_fits(est: Estimate, cfg: AuditConfig, n_sub: int,
              fit: Callable[[int, AuditConfig], Estimate]
              ) -> list[tuple[float, EpisodeLosses]] | None:
    """One fit per fraction ``j / n_sub`` (``fit(j, config)``; the estimate's own at 0), or
    None when one of them has no held-out evidence."""
    if est.evidence is None:
        return None
    # The previous state change as a covariate (the delta model's default) leans the fine
    # grid: re-gridded between commands, it already carries part of the next command's
    # effect, so the delta model is fit here on the shifted actions alone (measured on
    # 200 Hz bags: +0.09 frame of bias with it, none without). Target data need it.
    fine_cfg = (dataclasses.replace(cfg, velocity_covariate=False)
                if est.action_model == "delta" and cfg.velocity_covariate else cfg)
    out: list[tuple[float, EpisodeLosses]] = []
    for j in range(n_sub):
        if j == 0 and fine_cfg is cfg:
            out.append((0.0, est.evidence))
            continue
        f = fit(j, fine_cfg)
        if f.evidence is None:
            return None
        out.append((j / n_sub, f.evidence))
    return out
