"""The audit engine: numpy/scipy only, no ROS, torch or simulator imports."""
from .audit import Estimate, audit, decide, estimate
from .config import AuditConfig
from .corpus import Corpus, Episode, make_corpus
from .design import ShiftDesign, build_design, demo_split, make_rng, shift_grid
from .errors import ConfigError, CoreError, CorpusError
from .estimators import (ESTIMATORS, CorrelationEstimator, InSampleLagEstimator,
                         RandomEstimator, RidgeHuberEstimator, ShiftEstimator, VoteEstimator,
                         make_estimator)
from .perturb import (action_noise, circular_shift, fractional_delay, jittered_delay,
                      mix_sessions, reverse_actions)
from .repair import Relabel, label_shift, relabel_episode, relabel_indices, repair
from .report import SCHEMA, AuditReport, SessionEstimate, ShiftScore
from .search import Selection, select_shift

__all__ = [
    "AuditConfig", "AuditReport", "ConfigError", "CoreError", "Corpus", "CorpusError",
    "CorrelationEstimator", "ESTIMATORS", "Episode", "Estimate", "InSampleLagEstimator",
    "RandomEstimator", "Relabel", "RidgeHuberEstimator", "SCHEMA", "Selection",
    "SessionEstimate", "ShiftDesign", "ShiftEstimator", "ShiftScore", "VoteEstimator",
    "action_noise", "audit", "build_design", "circular_shift", "decide", "demo_split",
    "estimate", "fractional_delay", "jittered_delay", "label_shift", "make_corpus",
    "make_estimator", "make_rng", "mix_sessions", "relabel_episode", "relabel_indices",
    "repair", "reverse_actions", "select_shift", "shift_grid",
]
