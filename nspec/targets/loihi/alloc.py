"""Core allocators: pack blocks (resource vectors) into cores under every per-core limit.

All allocators are interchangeable: ``allocate(name, use, capacity, **opts) -> (cores, info)``
where ``cores`` is a list of lists of block indices. ``first_fit``: first-fit
decreasing, ordered by the largest share of any resource, by the sum of shares, and
by each resource's share; the best of these packings. ``optimal``: a 0/1 program
solved by HiGHS through ``scipy.optimize.milp`` with a time limit,

  min sum_c y_c   s.t.  sum_c x_bc = 1,  sum_b use_br x_bc <= cap_r y_c,  y_c >= y_(c+1),

over at most as many cores as first-fit used; when the solver stops without
a better solution, the first-fit packing is kept (``info["status"]`` says so).
``lower_bound``: blocks that can share a core with no other block count one
core each, plus the Martello-Toth L2 bound of the others per resource,
maximised over resources, or the size of a greedy clique of blocks that pairwise
cannot share a core, whichever is larger; ``violations`` lists every limit a packing breaks (tests use it).
"""

from __future__ import annotations

import math

import numpy as np

from .profile import RESOURCES


def _matrix(use: list[dict[str, int]]) -> np.ndarray:
    return np.array([[u[r] for r in RESOURCES] for u in use], dtype=float).reshape(len(use), len(RESOURCES))


def _cap(capacity: dict[str, int]) -> np.ndarray:
    return np.array([capacity[r] for r in RESOURCES], dtype=float)


def _pack(order: list[int], U: np.ndarray, cap: np.ndarray) -> list[list[int]]:
    cores: list[list[int]] = []
    load: list[np.ndarray] = []
    for b in order:
        for c, ld in enumerate(load):
            if np.all(ld + U[b] <= cap):
                cores[c].append(b)
                ld += U[b]
                break
        else:
            cores.append([b])
            load.append(U[b].copy())
    return cores


def first_fit(use: list[dict[str, int]], capacity: dict[str, int], **_) -> tuple[list[list[int]], dict]:
    """First-fit decreasing, sorted by the largest share of a core, then by each resource's share; the best."""
    U, cap = _matrix(use), _cap(capacity)
    S = U / cap
    keys = [np.max(S, axis=1), np.sum(S, axis=1)] + [S[:, k] for k in range(S.shape[1]) if np.any(S[:, k])]
    best: list[list[int]] | None = None
    for key in keys:
        order = sorted(range(len(use)), key=lambda b: (-float(key[b]), -float(np.max(S[b])), b))
        cores = _pack(order, U, cap)
        if best is None or len(cores) < len(best):
            best = cores
    return best or [], {"status": "first-fit decreasing"}


def optimal(use: list[dict[str, int]], capacity: dict[str, int], time_limit: float = 10.0,
            **_) -> tuple[list[list[int]], dict]:
    from scipy.optimize import Bounds, LinearConstraint, milp
    from scipy.sparse import coo_array

    start, _ = first_fit(use, capacity)
    B, C = len(use), len(start)
    lb = lower_bound(use, capacity)
    if B == 0 or C <= lb:
        return start, {"status": "first-fit is optimal (meets the lower bound)"}
    U, cap = _matrix(use), _cap(capacity)
    nx = B * C  # x[b, c] at b * C + c, then y[c]
    rows, cols, vals, lo, hi = [], [], [], [], []
    r = 0
    for b in range(B):  # each block on one core
        rows += [r] * C
        cols += [b * C + c for c in range(C)]
        vals += [1.0] * C
        lo.append(1.0)
        hi.append(1.0)
        r += 1
    for c in range(C):
        for k in range(len(RESOURCES)):
            nzb = np.flatnonzero(U[:, k])
            if nzb.size == 0:
                continue
            rows += [r] * (nzb.size + 1)
            cols += [int(b) * C + c for b in nzb] + [nx + c]
            vals += list(U[nzb, k]) + [-cap[k]]
            lo.append(-np.inf)
            hi.append(0.0)
            r += 1
    for c in range(C - 1):  # symmetry: use cores in order
        rows += [r, r]
        cols += [nx + c, nx + c + 1]
        vals += [1.0, -1.0]
        lo.append(0.0)
        hi.append(np.inf)
        r += 1
    A = coo_array((vals, (rows, cols)), shape=(r, nx + C)).tocsr()
    cost = np.concatenate([np.zeros(nx), np.ones(C)])
    res = milp(cost, constraints=LinearConstraint(A, lo, hi), integrality=np.ones(nx + C),
               bounds=Bounds(0, 1), options={"time_limit": float(time_limit), "disp": False})
    dual = getattr(res, "mip_dual_bound", None)  # a valid lower bound even when the time limit stops the solver
    bound = {"lower_bound": int(math.ceil(dual - 1e-6))} if dual is not None and np.isfinite(dual) else {}
    if res.x is None:
        return start, {"status": f"solver stopped ({res.message.strip()}); kept first-fit", **bound}
    x = np.round(res.x[:nx]).reshape(B, C)
    cores = [[int(b) for b in np.flatnonzero(x[:, c])] for c in range(C)]
    cores = [c for c in cores if c]
    if len(cores) >= len(start) or violations(cores, use, capacity):
        return start, {"status": f"solver: {res.message.strip()}; first-fit as good", **bound}
    proven = res.status == 0
    return cores, {"status": "optimal" if proven else f"best found in {time_limit:g} s ({res.message.strip()})",
                   **bound}


ALLOCATORS = {"first_fit": first_fit, "optimal": optimal}


def allocate(name: str, use, capacity, **opts):
    return ALLOCATORS[name](use, capacity, **opts)


def _l2(sizes: np.ndarray, cap: float) -> int:
    """Martello-Toth L2 lower bound for 1-D bin packing."""
    s = np.sort(sizes[sizes > 0])[::-1]
    if s.size == 0:
        return 0
    best = math.ceil(s.sum() / cap)
    small = np.unique(s[s <= cap / 2])
    if small.size > 64:  # every alpha gives a valid bound; a spread of them is enough
        small = small[np.linspace(0, small.size - 1, 64).astype(int)]
    for alpha in np.concatenate([[0.0], small]):
        n1 = s[s > cap - alpha]
        n2 = s[(s > cap / 2) & (s <= cap - alpha)]
        n3 = s[(s >= alpha) & (s <= cap / 2)]
        extra = max(0, math.ceil((n3.sum() - (n2.size * cap - n2.sum())) / cap - 1e-12))
        best = max(best, n1.size + n2.size + extra)
    return best


def lower_bound(use: list[dict[str, int]], capacity: dict[str, int]) -> int:
    """Blocks that fit beside no other block need a core each; the rest at least their L2 bound."""
    U, cap = _matrix(use), _cap(capacity)
    if not use:
        return 0
    fits = np.ones((len(use), len(use)), bool)
    for k in range(U.shape[1]):
        fits &= (U[:, k][:, None] + U[:, k][None, :]) <= cap[k]
    np.fill_diagonal(fits, False)
    alone = ~fits.any(axis=1)
    rest = U[~alone]
    bound = int(alone.sum()) + max([_l2(rest[:, k], cap[k]) for k in range(U.shape[1])] + [0])
    clash = ~fits
    np.fill_diagonal(clash, False)
    clique: list[int] = []  # greedy: blocks pairwise unable to share a core need a core each
    for b in np.argsort(-clash.sum(axis=1), kind="stable"):
        if all(clash[b, c] for c in clique):
            clique.append(int(b))
    return max(bound, len(clique))


def violations(cores: list[list[int]], use: list[dict[str, int]], capacity: dict[str, int]) -> list[str]:
    out = []
    placed = sorted(b for c in cores for b in c)
    if placed != list(range(len(use))):
        out.append("every block must be placed exactly once")
    for i, c in enumerate(cores):
        for r in RESOURCES:
            total = sum(use[b][r] for b in c)
            if total > capacity[r]:
                out.append(f"core {i}: {r} {total} > {capacity[r]}")
    return out
