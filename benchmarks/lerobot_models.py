"""Action-model candidates on the real G1 data, side by side (docs/lerobot.md).

Part 1, candidates: a plain per-shift ridge (alpha 0.01 on standardised inputs, seeded 70/30
demo split, held-out Huber on steps at or above the 60th motion percentile, +-15 frames),
the same protocol as the audit's engine but with the regressors spelled out, on the 14 arm
joints (and, for contrast, all 26 joints and the 12 hand joints) of the clean data and of
label-shifted copies (k = -5, -3, -1, 1, 3, 5). "exact" counts estimates equal to
clean - k; "min conf" is the lowest confidence over the shifted copies.

Part 2, the shipped audit (`actsync audit` defaults) on G1 with every k in -5..5.

Part 3, the candidates on the contract check's synthetic absolute targets
(``../shared/tools/checklib.py``: ``absolute_targets(synth_episodes(321, n_ep=120))``, 4 dims
with the gripper, +-10 frames), k = 0, -5, -2, 2, 4.

    .venv/bin/python benchmarks/lerobot_models.py [--part 1|2|3]
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
G1 = ROOT.parent / "shared" / "data" / "lerobot-g1-pick-bottle"
Arr = np.ndarray
Feats = Callable[[dict[str, Arr], Arr, int], list[Arr]]


def _huber(e: Arr, d: float = 1.0) -> Arr:
    a = np.abs(e)
    q = np.minimum(a, d)
    return q * (a - 0.5 * q)


def label_shift(eps: list[tuple[Arr, Arr]], k: int) -> list[tuple[Arr, Arr]]:
    out = []
    for s, a in eps:
        idx = np.arange(max(0, -k), len(a) - max(0, k))
        out.append((s[idx], a[idx + k]))
    return out


def curve(eps: list[tuple[Arr, Arr]], feats: Feats, span: tuple[int, int], K: int = 15,
          diag: bool = False, pct: float = 60.0, alpha: float = 0.01, seed: int = 0) -> Arr:
    """Held-out score per shift r in -K..K (rows t with Δs_t and Δs_{t-1} observed)."""
    rng = np.random.default_rng([seed, 0])
    n = len(eps)
    perm = rng.permutation(n)
    train = np.zeros(n, bool)
    train[perm[:int(min(max(round(0.7 * n), 1), n - 1))]] = True
    S = np.concatenate([e[0] for e in eps])
    A = np.concatenate([e[1] for e in eps])
    T = np.array([len(e[0]) for e in eps])
    ep = np.repeat(np.arange(n), T)
    lt = np.arange(len(S)) - (np.cumsum(T) - T)[ep]
    L = T[ep]
    has = lt <= L - 2
    D = np.zeros_like(S)
    D[has] = S[np.flatnonzero(has) + 1] - S[has]
    sd = D[has].std(0)
    sd[sd == 0] = 1
    mot = np.linalg.norm(D / sd, axis=1)
    moving = has & (mot >= np.percentile(mot[has], pct)) & (lt >= 1)
    trm = train[ep]
    ysd = D[moving & trm].std(0)
    ysd[ysd == 0] = 1
    Y = (D - D[moving & trm].mean(0)) / ysd
    V = np.zeros_like(Y)
    V[1:] = Y[:-1]
    ctx = {"S": S, "A": A, "V": V}
    out = []
    for r in range(-K, K + 1):
        rows = np.flatnonzero(moving & (lt + r + span[0] >= 0) & (lt + r + span[1] < L))
        blocks = feats(ctx, rows, r)
        tr = trm[rows]
        cols = [[b[:, j] for b in blocks] for j in range(Y.shape[1])] if diag else [
            [c for b in blocks for c in b.T]]
        tot, cnt = 0.0, 0
        for j, cs in enumerate(cols):
            X = np.stack(cs, 1)
            mu, sg = X[tr].mean(0), X[tr].std(0)
            sg[sg == 0] = 1
            X = (X - mu) / sg
            y = Y[rows][:, [j]] if diag else Y[rows]
            ym = y[tr].mean(0)
            W = np.linalg.solve(X[tr].T @ X[tr] + alpha * np.eye(X.shape[1]),
                                X[tr].T @ (y[tr] - ym))
            e = _huber(y[~tr] - (X[~tr] @ W + ym))
            tot += float(e.sum())
            cnt += e.size
        out.append(tot / cnt)
    return np.array(out)


def pick(sc: Arr, K: int = 15) -> tuple[int, float]:
    o = np.argsort(sc, kind="stable")
    return int(o[0]) - K, float((sc[o[1]] - sc[o[0]]) / sc[o[1]])


def _da(c: dict[str, Arr], rows: Arr, r: int) -> Arr:
    return c["A"][rows + r] - c["A"][rows + r - 1]


CANDIDATES: dict[str, tuple[Feats, tuple[int, int]]] = {
    "raw action a_{t+r} + prev change (delta model)":
        (lambda c, rows, r: [c["A"][rows + r], c["V"][rows]], (0, 0)),
    "target error a_{t+r} - s_t":
        (lambda c, rows, r: [c["A"][rows + r] - c["S"][rows]], (0, 0)),
    "target error + prev change":
        (lambda c, rows, r: [c["A"][rows + r] - c["S"][rows], c["V"][rows]], (0, 0)),
    "target change Δa_{t+r}":
        (lambda c, rows, r: [_da(c, rows, r)], (-1, 0)),
    "target change + prev change (shipped)":
        (lambda c, rows, r: [_da(c, rows, r), c["V"][rows]], (-1, 0)),
    "target change + target error + prev change":
        (lambda c, rows, r: [_da(c, rows, r), c["A"][rows + r] - c["S"][rows], c["V"][rows]],
         (-1, 0)),
    "target change + two previous changes":
        (lambda c, rows, r: [_da(c, rows, r), c["V"][rows], c["V"][rows - 1]], (-1, 0)),
    "second difference of target + prev change":
        (lambda c, rows, r: [_da(c, rows, r) - _da(c, rows - 1, r), c["V"][rows]], (-2, 0)),
    "target changes at r and r+1 + prev change":
        (lambda c, rows, r: [_da(c, rows, r), _da(c, rows + 1, r), c["V"][rows]], (-1, 1)),
}


def g1() -> list[tuple[Arr, Arr]]:
    import pyarrow.parquet as pq

    eps = []
    for f in sorted((G1 / "data").glob("chunk-*/episode_*.parquet")):
        t = pq.read_table(f, columns=["observation.state", "action"])
        eps.append(tuple(np.stack(t.column(c).to_numpy(zero_copy_only=False)).astype(float)
                         for c in ("observation.state", "action")))
    return eps  # type: ignore[return-value]


def part1() -> None:
    eps = g1()
    sets = {"arms (14)": [(s[:, :14], a[:, :14]) for s, a in eps],
            "all (26)": eps, "hands (12)": [(s[:, 14:], a[:, 14:]) for s, a in eps]}
    print("| joints | model | per-joint | clean estimate (confidence) | exact of 6 | min conf |")
    print("|---|---|---|---|---|---|")
    for set_name, data in sets.items():
        for name, (f, span) in CANDIDATES.items():
            if set_name != "arms (14)" and "shipped" not in name and "error + prev" not in name:
                continue
            for diag in ((False, True) if set_name == "arms (14)" and ("shipped" in name
                         or "delta" in name or "error + prev" in name) else (False,)):
                r0, c0 = pick(curve(data, f, span, diag=diag))
                got = [pick(curve(label_shift(data, k), f, span, diag=diag))
                       for k in (-5, -3, -1, 1, 3, 5)]
                exact = sum(r == r0 - k for (r, _), k in zip(got, (-5, -3, -1, 1, 3, 5)))
                print(f"| {set_name} | {name} | {'yes' if diag else 'no'} | {r0:+d} ({c0:.3f}) "
                      f"| {exact}/6 | {min(c for _, c in got):.3f} |", flush=True)
    f, span = CANDIDATES["target change + prev change (shipped)"]
    arms = sets["arms (14)"]
    for label, kw in (("motion percentile 40", {"pct": 40.0}),
                      ("motion percentile 80", {"pct": 80.0}), ("alpha 10", {"alpha": 10.0}),
                      ("split seed 1", {"seed": 1}), ("split seed 2", {"seed": 2})):
        r0, c0 = pick(curve(arms, f, span, **kw))  # type: ignore[arg-type]
        print(f"| arms (14) | shipped, {label} | no | {r0:+d} ({c0:.3f}) | | |", flush=True)


def part3() -> None:
    sys.path.insert(0, str(ROOT.parent / "shared" / "tools"))
    from checklib import absolute_targets, synth_episodes

    data = [(e["state"].astype(float), e["action"].astype(float))
            for e in absolute_targets(synth_episodes(321, n_ep=120))]
    print("| model | k: estimate (confidence) |")
    print("|---|---|")
    for name in ("target error a_{t+r} - s_t", "target error + prev change",
                 "target change + prev change (shipped)",
                 "target change + target error + prev change"):
        f, span = CANDIDATES[name]
        got = []
        for k in (0, -5, -2, 2, 4):
            r, c = pick(curve(label_shift(data, k), f, span, K=10), K=10)
            got.append(f"{k:+d}: {r:+d} ({c:.3f})")
        print(f"| {name} | {', '.join(got)} |", flush=True)


def part2() -> None:
    from actsync_ros import audit, load
    from actsync_ros.core.repair import label_shift as shift_corpus

    c = load(G1)
    base = audit(c)
    print(f"clean: shift {base.shift:+d} confidence {base.confidence:.3f} "
          f"({base.action_model}; {base.action_model_reason})")
    print("| injected k | estimate | estimate - clean | confidence | decision |")
    print("|---|---|---|---|---|")
    for k in (-5, -4, -3, -2, -1, 1, 2, 3, 4, 5):
        r = audit(shift_corpus(c, k))
        print(f"| {k:+d} | {r.shift:+d} | {r.shift - base.shift:+d} | {r.confidence:.3f} "
              f"| {r.decision} |", flush=True)
    d = audit(c, action_model="delta")
    print(f"raw-action (delta) model: shift {d.shift:+d} confidence {d.confidence:.3f} "
          f"decision {d.decision}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("1", "2", "3"))
    args = ap.parse_args()
    if args.part in (None, "1"):
        part1()
    if args.part in (None, "2"):
        part2()
    if args.part in (None, "3"):
        part3()
    sys.exit(0)
