"""The conditions of a validation run: each is one small object that builds its training set
from the clean episodes by a chain of relabellings, and every kind of timing fault is one
small object that says how the clean labels are corrupted and which finer repair it tests.

A relabelling is an *offset*: column j of step t takes a_{t + o[j]} (interpolated for a real
offset, ``core.repair.relabel_actions``), trimming the steps whose source lies outside the
episode. An offset is a number (every demo, every dimension), a tuple (one per dimension, every
demo) or a mapping from demo name to one offset per dimension (demos it does not name keep
their labels), which is what ``core.parts.plan_parts`` returns.

All conditions of a run train on the same observation steps: per episode the intersection of
the steps each matched condition keeps. Each keeps the original rows whose labels are valid
after every relabelling of its chain, so the rule holds for per-dimension, per-demo and
fractional offsets alike.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..core.repair import relabel_actions
from .bc import BCDataset, data_digest
from .errors import LearnError

__all__ = ["Offset", "Condition", "ConditionData", "Kind", "KINDS", "KIND_NAMES",
           "FINER_CONDITIONS", "MAIN_CONDITIONS", "OPTIONAL_CONDITIONS", "GRIPPER_DIM",
           "DRIFT_ALIGNED", "offsets_for", "negate", "make_conditions", "build_training_sets",
           "condition_chains", "build_conditions"]

#: a relabelling: one number, one per dimension, or demo name -> one per dimension
Offset = float | tuple[float, ...] | Mapping[str, Sequence[float]]

MAIN_CONDITIONS = ("clean", "corrupt", "actsync", "oracle")
OPTIONAL_CONDITIONS = ("wrong_sign", "corrupt_2x")
FINER_CONDITIONS = ("per_channel", "subframe", "per_segment")
GRIPPER_DIM = 6          # the gripper column of robosuite's 7-D OSC_POSE action
DRIFT_ALIGNED = 0.6      # drift: this fraction of the demos (in file order) stays aligned


def offsets_for(offset: Offset, demo: str, width: int) -> NDArray[np.float64]:
    """The offset of ``demo`` as one value per action dimension."""
    if isinstance(offset, Mapping):
        o = offset.get(demo)
        return np.zeros(width) if o is None else np.asarray(o, dtype=np.float64).reshape(width)
    return np.broadcast_to(np.asarray(offset, dtype=np.float64), (width,)).copy()


def negate(offset: Offset) -> Offset:
    """The relabelling that undoes ``offset`` (up to trimming and interpolation)."""
    if isinstance(offset, Mapping):
        return {k: tuple(-float(x) for x in v) for k, v in offset.items()}
    if isinstance(offset, tuple):
        return tuple(-x for x in offset)
    return -offset


@dataclass(frozen=True)
class ConditionData:
    name: str
    chain: tuple[Offset, ...]    # relabel offsets applied to the clean data, in order
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    digest: str                  # content hash of (x, y)
    steps_factor: int = 1        # corrupt_2x trains twice as long


@dataclass(frozen=True)
class Condition:
    """One training condition: the clean labels relabelled by ``chain``, in order."""
    name: str
    chain: tuple[Offset, ...] = ()
    steps_factor: int = 1

    def label(self, demo: str, actions: NDArray[np.float64]
              ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Original rows kept and their labels after the whole chain."""
        keep = np.arange(actions.shape[0], dtype=np.int64)
        labels = actions
        for off in self.chain:
            o = offsets_for(off, demo, actions.shape[1])
            if not np.any(o):
                continue
            k, labels = relabel_actions(labels, o)
            keep = keep[k]
        return keep, labels


# ---------------------------------------------------------------------------- kinds


@dataclass(frozen=True)
class Kind:
    """A timing fault: how the clean labels are corrupted by ``amount`` and which finer repair
    (``core.parts.plan_parts`` options, as ``actsync repair`` would apply them) it tests."""
    name: str
    finer: str | None = None     # the finer repair's condition name (None: label_shift)
    integer: bool = True         # the amount must be a whole number of frames
    by: str | None = None        # plan_parts(by=...)
    per_channel: bool = False
    subframe: bool = False
    help: str = ""

    def check(self, amount: float) -> None:
        if float(amount) == 0:
            raise LearnError("--shift must be a non-zero label shift K")
        if self.integer and float(amount) != round(float(amount)):
            raise LearnError(f"--kind {self.name} needs a whole number of frames, got "
                             f"--shift {amount:g} (use --kind fractional)")

    def corruption(self, ds: BCDataset, amount: float) -> Offset:
        """The injected relabelling of the clean data."""
        k = float(amount)
        if self.name == "label_shift":
            return int(round(k))
        if self.name == "fractional":
            return k
        width = int(ds.actions[0].shape[1]) if ds.actions else 0
        if self.name == "gripper_lag":
            if width <= GRIPPER_DIM:
                raise LearnError(f"{ds.path}: gripper_lag shifts action dimension "
                                 f"{GRIPPER_DIM} (the OSC gripper) but the actions have "
                                 f"{width} dimensions")
            return tuple(float(k) if j == GRIPPER_DIM else 0.0 for j in range(width))
        if self.name == "drift":
            n = len(ds.names)
            first = int(np.floor(DRIFT_ALIGNED * n + 1e-9))
            return {name: tuple([0.0 if i < first else k] * width)
                    for i, name in enumerate(ds.names)}
        raise LearnError(f"unknown kind {self.name!r}")

    def conditions(self, names: Sequence[str]) -> tuple[str, ...]:
        """The condition names of a run of this kind: the main ones, the finer repair just
        before the oracle, then the optional ones asked for (``names``)."""
        main = ("clean", "corrupt", "actsync") + ((self.finer,) if self.finer else ()) + (
            "oracle",)
        return main + tuple(c for c in OPTIONAL_CONDITIONS if c in names)


KINDS: dict[str, Kind] = {k.name: k for k in (
    Kind("label_shift", help="every action dimension shifted by K frames (a_t <- a_{t+K})"),
    Kind("gripper_lag", "per_channel", per_channel=True,
         help=f"only the gripper (dimension {GRIPPER_DIM}) shifted by K, the arm aligned"),
    Kind("fractional", "subframe", integer=False, subframe=True,
         help="labels delayed by a real number K of frames (linear interpolation)"),
    Kind("drift", "per_segment", by="segment",
         help=f"the first {DRIFT_ALIGNED:.0%} of the demos aligned, the rest shifted by K"),
)}
KIND_NAMES = tuple(KINDS)


def make_conditions(corruption: Offset, names: Sequence[str], actsync: float | None,
                    finer: Offset | None = None) -> dict[str, Condition]:
    """The condition objects of ``names``: ``actsync`` is the whole-corpus audit's shift
    (None: it abstained, the condition stays corrupted), ``finer`` the finer repair's offsets
    (None: nothing to repair by, it stays corrupted)."""
    c = corruption
    table = {
        "clean": Condition("clean"),
        "corrupt": Condition("corrupt", (c,)),
        "actsync": Condition("actsync", (c,) if actsync is None else (c, actsync)),
        "oracle": Condition("oracle", (c, negate(c))),
        "wrong_sign": Condition("wrong_sign", (c, c)),
        "corrupt_2x": Condition("corrupt_2x", (c,), steps_factor=2),
    }
    for f in FINER_CONDITIONS:
        table[f] = Condition(f, (c,) if finer is None else (c, finer))
    unknown = [n for n in names if n not in table]
    if unknown:
        raise LearnError(f"unknown condition(s) {', '.join(unknown)}")
    return {n: table[n] for n in names}


def build_training_sets(ds: BCDataset, conditions: Mapping[str, Condition],
                        matched: Sequence[str]) -> dict[str, ConditionData]:
    """Training sets on the common timesteps: per episode the intersection over ``matched``
    of the steps each keeps; the other conditions use the common steps they can label."""
    xs: dict[str, list[NDArray[np.float64]]] = {n: [] for n in conditions}
    ys: dict[str, list[NDArray[np.float64]]] = {n: [] for n in conditions}
    for demo, obs, acts in zip(ds.names, ds.obs, ds.actions):
        labelled = {n: c.label(demo, acts) for n, c in conditions.items()}
        common = np.arange(acts.shape[0], dtype=np.int64)
        for n in matched:
            common = np.intersect1d(common, labelled[n][0])
        if common.size == 0:
            continue
        for n, (keep, labels) in labelled.items():
            sel = np.isin(keep, common)
            xs[n].append(obs[keep[sel]])
            ys[n].append(labels[sel])
    out = {}
    for n, cond in conditions.items():
        if not xs[n]:
            raise LearnError(f"{ds.path}: no episode keeps a step that every condition can "
                             f"label (each needs more steps than its shifts remove), nothing "
                             f"is left to train on")
        x, y = np.concatenate(xs[n]), np.concatenate(ys[n])
        out[n] = ConditionData(n, cond.chain, x, y, data_digest(x, y), cond.steps_factor)
    return out


# ---------------------------------------------------------------------------- label shift


def condition_chains(shift: int, actsync_shift: int | None) -> dict[str, tuple[Offset, ...]]:
    """Relabelling chains of the label-shift conditions; ``actsync_shift`` None = abstained."""
    conds = make_conditions(int(shift), (*MAIN_CONDITIONS, *OPTIONAL_CONDITIONS),
                            None if actsync_shift is None else int(actsync_shift))
    return {n: c.chain for n, c in conds.items()}


def build_conditions(ds: BCDataset, shift: int, actsync_shift: int | None,
                     names: Sequence[str] = MAIN_CONDITIONS) -> dict[str, ConditionData]:
    """Training sets of the label-shift conditions ``names`` on the common timesteps of the
    four main conditions (the wrong-sign repair loses |K| more per episode)."""
    every = make_conditions(int(shift), (*MAIN_CONDITIONS, *[n for n in names
                                                             if n not in MAIN_CONDITIONS]),
                            None if actsync_shift is None else int(actsync_shift))
    sets = build_training_sets(ds, every, MAIN_CONDITIONS)
    return {n: sets[n] for n in names}
