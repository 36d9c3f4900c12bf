"""The pose of one frame in another from TF messages (``/tf`` and ``/tf_static``): the
transforms of each parent -> child edge collected as time series, the chain between two
frames found in the tree, and the poses along it composed on the samples of its moving edges.

A pose is 7 numbers: translation xyz and rotation quaternion xyzw. Pure numpy.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .errors import ReaderError

__all__ = ["TfSpec", "TfEdges", "Chain", "TF_TOPIC", "TF_STATIC_TOPIC", "TF_FIELDS",
           "parse_tf_spec", "compose", "tf_key"]

FloatArray = NDArray[np.float64]
TF_TOPIC, TF_STATIC_TOPIC = "/tf", "/tf_static"
#: what a TF state stream may take from the composed pose
TF_FIELDS = {"position": slice(0, 3), "orientation": slice(3, 7), "pose": slice(0, 7)}


class TfSpec(NamedTuple):
    base: str
    tip: str
    field: str      # position | orientation | pose


def parse_tf_spec(text: str, where: str) -> TfSpec:
    """``BASE->TIP`` or ``BASE->TIP:FIELD`` (position, the default; orientation; pose)."""
    chain, _, fld = text.partition(":")
    base, arrow, tip = chain.partition("->")
    base, tip, fld = _frame(base), _frame(tip), fld or "position"
    if not arrow or not base or not tip or base == tip:
        raise ReaderError(f"{where}: a TF state is /tf:BASE->TIP (two different frames, "
                          f"e.g. /tf:base_link->tool0), got {text!r}")
    if fld not in TF_FIELDS:
        raise ReaderError(f"{where}: a TF state takes {', '.join(TF_FIELDS)} of the pose, "
                          f"got {fld!r}")
    return TfSpec(base, tip, fld)


def _frame(name: str) -> str:
    return name.strip().lstrip("/")


class Edge(NamedTuple):
    parent: str
    child: str


@dataclass
class _Series:
    t: list[FloatArray] = field(default_factory=list)
    x: list[FloatArray] = field(default_factory=list)
    static: bool = False


class Chain(NamedTuple):
    """The edges from BASE to TIP: each walked forwards (parent to child) or backwards."""

    steps: tuple[tuple[Edge, bool], ...]    # (edge, inverted)

    def describe(self, static: set[Edge]) -> list[str]:
        return [f"{e.parent}->{e.child}" + (" (inverted)" if inv else "")
                + (" (static)" if e in static else "") for e, inv in self.steps]


class TfEdges:
    """Transforms per edge, in arrival order; an edge from ``/tf_static`` is constant."""

    def __init__(self) -> None:
        self._series: dict[Edge, _Series] = {}

    def add(self, parent: str, child: str, t: FloatArray, x: FloatArray, static: bool) -> None:
        s = self._series.setdefault(Edge(_frame(parent), _frame(child)), _Series())
        s.t.append(np.asarray(t, dtype=np.float64))
        s.x.append(np.asarray(x, dtype=np.float64))
        s.static = s.static or static

    @property
    def frames(self) -> list[str]:
        return sorted({f for e in self._series for f in e})

    @property
    def static(self) -> set[Edge]:
        return {e for e, s in self._series.items() if s.static}

    def chain(self, spec: TfSpec, where: str) -> Chain:
        """The path BASE -> TIP through the tree (edges may be walked backwards), else a
        ReaderError naming the frames seen."""
        seen = self.frames
        for f in (spec.base, spec.tip):
            if f not in seen:
                raise ReaderError(f"{where}: no frame {f!r} in {TF_TOPIC} or {TF_STATIC_TOPIC} "
                                  f"(frames seen: {', '.join(seen) or 'none'})")
        nbrs: dict[str, list[tuple[str, Edge, bool]]] = {}
        for e in self._series:
            nbrs.setdefault(e.parent, []).append((e.child, e, False))
            nbrs.setdefault(e.child, []).append((e.parent, e, True))
        back: dict[str, tuple[str, Edge, bool]] = {}
        todo, done = [spec.base], {spec.base}
        while todo:   # breadth first: the shortest chain
            cur = todo.pop(0)
            for nxt, e, inv in nbrs.get(cur, ()):
                if nxt not in done:
                    done.add(nxt)
                    back[nxt] = (cur, e, inv)
                    todo.append(nxt)
        if spec.tip not in done:
            raise ReaderError(f"{where}: frames {spec.base!r} and {spec.tip!r} are not "
                              f"connected by {TF_TOPIC}/{TF_STATIC_TOPIC} (frames seen: "
                              f"{', '.join(seen)}; transforms: "
                              f"{', '.join(f'{e.parent}->{e.child}' for e in self._series)})")
        steps: list[tuple[Edge, bool]] = []
        cur = spec.tip
        while cur != spec.base:
            prev, e, inv = back[cur]
            steps.append((e, inv))
            cur = prev
        return Chain(tuple(reversed(steps)))

    def series(self, e: Edge) -> tuple[FloatArray, FloatArray]:
        """The edge's samples in time order, non-finite rows and repeated stamps dropped."""
        s = self._series[e]
        t, x = np.concatenate(s.t), np.concatenate(s.x)
        ok = np.isfinite(t) & np.isfinite(x).all(axis=1)
        t, x = t[ok], x[ok]
        order = np.argsort(t, kind="stable")
        t, x = t[order], x[order]
        keep = np.ones(len(t), dtype=bool)
        keep[1:] = np.diff(t) > 0
        return t[keep], x[keep]


def compose(edges: TfEdges, chain: Chain, where: str) -> tuple[FloatArray, FloatArray]:
    """The pose of the chain's tip in its base at the samples of its moving edge with the most
    samples; the other moving edges are interpolated there (times outside them are dropped),
    static edges (or edges sent once) taken as constant."""
    static = edges.static
    data = {e: edges.series(e) for e, _ in chain.steps}
    moving = [e for e, _ in chain.steps if e not in static and len(data[e][0]) > 1]
    if not moving:
        raise ReaderError(f"{where}: every transform on the chain "
                          f"{' '.join(chain.describe(static))} is static; nothing moves")
    t = data[max(moving, key=lambda e: len(data[e][0]))][0]
    for e in moving:
        te = data[e][0]
        t = t[(t >= te[0]) & (t <= te[-1])]
    pose = np.zeros((len(t), 7))
    pose[:, 6] = 1.0
    for e, inv in chain.steps:
        te, xe = data[e]
        if len(te) == 0:
            raise ReaderError(f"{where}: the transform {e.parent}->{e.child} has no finite "
                              f"sample")
        x = _at(te, xe, t) if e in moving else np.repeat(xe[-1:], len(t), axis=0)
        pose = _mul(pose, _inverse(x) if inv else x)
    return t, pose


def _at(te: FloatArray, xe: FloatArray, t: FloatArray) -> FloatArray:
    """Linear in translation, normalised linear (sign-aligned) in rotation."""
    out = np.empty((len(t), 7))
    for j in range(3):
        out[:, j] = np.interp(t, te, xe[:, j])
    q = xe[:, 3:7].copy()
    flip = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0   # keep neighbours in one hemisphere
    sign = np.concatenate([[1.0], np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)])
    q *= sign[:, None]
    for j in range(4):
        out[:, 3 + j] = np.interp(t, te, q[:, j])
    out[:, 3:7] /= np.linalg.norm(out[:, 3:7], axis=1, keepdims=True)
    return out


def _qmul(a: FloatArray, b: FloatArray) -> FloatArray:
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=1)


def _rotate(q: FloatArray, v: FloatArray) -> FloatArray:
    u, w = q[:, :3], q[:, 3:4]
    c = np.cross(u, v)
    return v + 2.0 * (w * c + np.cross(u, c))


def _mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Pose a then pose b (b expressed in a's child frame)."""
    qa = a[:, 3:7] / np.linalg.norm(a[:, 3:7], axis=1, keepdims=True)
    return np.concatenate([a[:, :3] + _rotate(qa, b[:, :3]), _qmul(qa, b[:, 3:7])], axis=1)


def _inverse(x: FloatArray) -> FloatArray:
    q = x[:, 3:7] / np.linalg.norm(x[:, 3:7], axis=1, keepdims=True)
    qi = q * np.array([-1.0, -1.0, -1.0, 1.0])
    return np.concatenate([-_rotate(qi, x[:, :3]), qi], axis=1)


def tf_key(spec: TfSpec, given: str | None) -> str:
    """The feature name of a TF state stream (``tool_pos`` for tool's position)."""
    suffix = {"position": "pos", "orientation": "quat", "pose": "pose"}[spec.field]
    return given or f"{spec.tip.replace('/', '_')}_{suffix}"
