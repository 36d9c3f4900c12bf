"""The pose of one frame in another from TF messages (``/tf`` and ``/tf_static``): the
transforms of each parent -> child edge collected as time series, the chain between two
frames found in the tree, and the poses along it composed on the samples of its moving edges.
A bag composes once, when every transform is in (:func:`compose`); the live node composes
the same way as the transforms arrive (:class:`TfStream`), keeping only what it still needs.

A pose is 7 numbers: translation xyz and rotation quaternion xyzw. Pure numpy.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .errors import ReaderError

__all__ = ["TfSpec", "TfEdges", "Chain", "Edge", "TfStream", "TF_TOPIC", "TF_STATIC_TOPIC",
           "TF_FIELDS", "parse_tf_spec", "compose", "tf_key", "is_tf_spec"]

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


def is_tf_spec(topic: str) -> bool:
    """Whether a state topic names a TF chain (``/tf:BASE->TIP``) rather than a topic."""
    head, sep, rest = topic.partition(":")
    return head == TF_TOPIC and bool(sep) and "->" in rest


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
        if not ok.all():
            t, x = t[ok], x[ok]
        step = np.diff(t)
        if (step < 0).any():   # arrival order is almost always time order
            order = np.argsort(t, kind="stable")
            t, x = t[order], x[order]
            step = np.diff(t)
        if (step > 0).all():   # no repeated stamp: nothing to drop
            return t, x
        keep = np.ones(len(t), dtype=bool)
        keep[1:] = step > 0
        return t[keep], x[keep]

    @property
    def edges(self) -> list[Edge]:
        return list(self._series)

    def drop(self, e: Edge) -> None:
        del self._series[e]

    def forget(self, e: Edge, before: float) -> None:
        """Drop the samples of ``e`` older than its newest one at or before ``before`` (which
        interpolation after ``before`` still needs), keeping at least two: what a live
        stream holds stays bounded."""
        t, x = self.series(e)
        first = max(min(int(np.searchsorted(t, before, side="right")) - 1, len(t) - 2), 0)
        s = self._series[e]
        s.t, s.x = [t[first:]], [x[first:]]


#: a transform of /tf that has been seen once is taken as moving (its next sample is awaited)
#: until the chain's busiest moving edge has this many samples; then it counts as sent once
LIVE_WAIT_SAMPLES = 50


class TfStream:
    """Live TF for one chain: transforms go in as they arrive (:meth:`add_message`), and
    :meth:`poses` gives the poses of TIP in BASE not given before that are final now: at the
    samples of the chain's busiest moving edge, where every moving edge has a sample at or
    after them. The chain search and the composition are the bag's (:meth:`TfEdges.chain`,
    :func:`compose`); samples no later pose needs are dropped."""

    def __init__(self, spec: TfSpec, where: str) -> None:
        self.spec = spec
        self.where = where
        self.edges = TfEdges()
        self.chain: Chain | None = None
        self.problem = ""       # why no pose comes out now (a frame missing, nothing moving)
        self._seen: dict[Edge, int] = {}    # samples per edge since the start
        # each edge's latest rotation: a sample's quaternion is kept in the same hemisphere,
        # as the bag's interpolation aligns the whole series
        self._last_q: dict[Edge, FloatArray] = {}
        self._done = -np.inf    # the newest time given out

    def add_message(self, names: tuple[str, ...] | None, values: FloatArray, static: bool,
                    receive_time: float) -> bool:
        """One TF message: its frame ids (parent, child per transform) and the table's nine
        numbers per transform (stamp sec, nanosec, translation xyz, rotation xyzw). A zero
        stamp is the receive time. False when the message is malformed (nothing taken)."""
        names = names or ()
        k = len(names) // 2
        if k == 0 or len(names) != 2 * k or values.size != 9 * k:
            return False
        rows = values.reshape(k, 9)
        stamp = rows[:, 0] + 1e-9 * rows[:, 1]
        stamp = np.where((rows[:, 0] == 0) & (rows[:, 1] == 0), receive_time, stamp)
        on_chain = None if self.chain is None else {e for e, _ in self.chain.steps}
        for j in range(k):
            e = Edge(_frame(names[2 * j]), _frame(names[2 * j + 1]))
            if on_chain is not None and e not in on_chain:
                continue      # the chain is known: other frames are not needed
            x = rows[j, 2:9].copy()
            last = self._last_q.get(e)
            if last is not None and float(np.dot(x[3:], last)) < 0:
                x[3:] = -x[3:]   # the same rotation, in its predecessor's hemisphere
            self._last_q[e] = x[3:]
            self.edges.add(e.parent, e.child, stamp[j:j + 1], x[None, :], static)
            self._seen[e] = self._seen.get(e, 0) + 1
        return True

    def poses(self) -> tuple[FloatArray, FloatArray]:
        """(times, poses as 7 columns) final since the last call; none while the chain is
        incomplete or nothing on it moves yet (``problem`` says why)."""
        none = np.empty(0), np.empty((0, 7))
        if self.chain is None:
            try:
                self.chain = self.edges.chain(self.spec, self.where)
            except ReaderError as err:
                self.problem = str(err)
                for e in self.edges.edges:
                    self.edges.forget(e, np.inf)
                return none
            on_chain = {e for e, _ in self.chain.steps}
            for e in self.edges.edges:
                if e not in on_chain:
                    self.edges.drop(e)
        static = self.edges.static
        moving = [e for e, _ in self.chain.steps if e not in static]
        busiest = max((self._seen[e] for e in moving), default=0)
        waiting = [e for e in moving if self._seen[e] < 2]
        if waiting and busiest < LIVE_WAIT_SAMPLES:
            self.problem = (f"{self.where}: waiting for a second transform of "
                            f"{', '.join(f'{e.parent}->{e.child}' for e in waiting)}")
            return none
        try:
            t, pose = compose(self.edges, self.chain, self.where,
                              base=max(moving, key=self._seen.__getitem__, default=None))
        except ReaderError as err:
            self.problem = str(err)
            return none
        self.problem = ""
        new = t > self._done
        t, pose = t[new], pose[new]
        if len(t):
            self._done = float(t[-1])
            for e in moving:
                self.edges.forget(e, self._done)
        return t, pose


#: a pose per sample, as seven columns: translation xyz, rotation quaternion xyzw
Pose = list[FloatArray]
#: samples composed at a time (the products along the chain stay in the cache)
COMPOSE_BLOCK = 1 << 15


class _Moving(NamedTuple):
    """A moving edge's samples with every rotation in its predecessor's hemisphere."""

    t: FloatArray
    x: FloatArray       # translation xyz, rotation xyzw (sign-aligned)


def compose(edges: TfEdges, chain: Chain, where: str, base: Edge | None = None
            ) -> tuple[FloatArray, FloatArray]:
    """The pose of the chain's tip in its base at the samples of its moving edge with the most
    samples (or of ``base``, when it is one of them); the other moving edges are interpolated
    there (times outside them are dropped), static edges (or edges sent once) taken as
    constant. Composed block by block (each sample on its own: the same numbers at once)."""
    static = edges.static
    data = {e: edges.series(e) for e, _ in chain.steps}
    moving = [e for e, _ in chain.steps if e not in static and len(data[e][0]) > 1]
    if not moving:
        raise ReaderError(f"{where}: every transform on the chain "
                          f"{' '.join(chain.describe(static))} is static; nothing moves")
    if base not in moving:
        base = max(moving, key=lambda e: len(data[e][0]))
    t = data[base][0]
    for e in moving:
        te = data[e][0]
        t = t[(t >= te[0]) & (t <= te[-1])]
    for e, _ in chain.steps:
        if len(data[e][0]) == 0:
            raise ReaderError(f"{where}: the transform {e.parent}->{e.child} has no finite "
                              f"sample")
    # a static edge as seven constants (0-d arrays), broadcast against the moving ones
    steps: list[tuple[_Moving | Pose, bool]] = [
        (_aligned(*data[e]) if e in moving else [np.array(v) for v in data[e][1][-1]], inv)
        for e, inv in chain.steps]
    out = np.empty((len(t), 7))
    for a in range(0, len(t), COMPOSE_BLOCK):
        tb = t[a:a + COMPOSE_BLOCK]
        pose: Pose | None = None     # the base's own pose: none to multiply by
        for step, inv in steps:
            x = _at(step, tb) if isinstance(step, _Moving) else step
            if inv:
                x = _inverse(x)
            pose = x if pose is None else _mul(pose, x)
        assert pose is not None
        out[a:a + len(tb)] = np.stack(np.broadcast_arrays(*pose), axis=1)
    return t, out


def _aligned(te: FloatArray, xe: FloatArray) -> _Moving:
    q = xe[:, 3:7]
    flip = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0   # keep neighbours in one hemisphere
    if not flip.any():
        return _Moving(te, xe)
    sign = np.concatenate([[1.0], np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)])
    x = xe.copy()
    x[:, 3:7] *= sign[:, None]
    return _Moving(te, x)


def _at(m: _Moving, t: FloatArray) -> Pose:
    """Linear in translation, normalised linear (sign-aligned) in rotation. Where every time
    is one of the edge's samples (the edge the times come from, or one sent with it), the
    samples themselves: what interpolation gives at a sample, without a search per column."""
    at = np.minimum(np.searchsorted(m.t, t), len(m.t) - 1)
    if np.array_equal(m.t[at], t):
        rows = m.x[at].T
        return list(rows[:3]) + _unit(list(rows[3:]))
    out = [np.interp(t, m.t, m.x[:, j]) for j in range(3)]
    return out + _unit([np.interp(t, m.t, m.x[:, j]) for j in range(3, 7)])


def _unit(q: Pose) -> Pose:
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return [c / n for c in q]


def _qmul(a: Pose, b: Pose) -> Pose:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz]


def _cross(u: Pose, v: Pose) -> Pose:
    return [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]


def _rotate(q: Pose, v: Pose) -> Pose:
    u, w = q[:3], q[3]
    c = _cross(u, v)
    cc = _cross(u, c)
    return [v[j] + 2.0 * (w * c[j] + cc[j]) for j in range(3)]


def _mul(a: Pose, b: Pose) -> Pose:
    """Pose a then pose b (b expressed in a's child frame)."""
    qa = _unit(a[3:7])
    r = _rotate(qa, b[:3])
    return [a[j] + r[j] for j in range(3)] + _qmul(qa, b[3:7])


def _inverse(x: Pose) -> Pose:
    q = _unit(x[3:7])
    qi = [-q[0], -q[1], -q[2], q[3]]
    return [-c for c in _rotate(qi, x[:3])] + qi


def tf_key(spec: TfSpec, given: str | None) -> str:
    """The feature name of a TF state stream (``tool_pos`` for tool's position)."""
    suffix = {"position": "pos", "orientation": "quat", "pose": "pose"}[spec.field]
    return given or f"{spec.tip.replace('/', '_')}_{suffix}"
