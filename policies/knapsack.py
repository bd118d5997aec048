"""Exact 0/1 knapsack for the iKnap communication selector.

Each communication cycle the selector chooses which (sender, receiver, subject)
observation messages to send: item ``i`` has utility ``values[i]`` and bandwidth
``costs[i]``, and the selected bandwidth must not exceed the budget ``B``.
:func:`solve` maximises the total utility of the selection.

Method
------
Dynamic programming over integer cost units. The budget is cut into ``units``
units of ``resolution = B / units`` bandwidth each (slightly less, see below)
and every cost is rounded **up** to whole units,
``w_i = ceil(c_i / resolution)``, with capacity ``W = units``. The DP then
returns the exact optimum of this *rounded* problem in ``O(N * W)`` time. Since
``c_i <= w_i * resolution`` holds in exact arithmetic (checked with an
error-free product, not just a float comparison) and
``units * resolution <= B``, any selection feasible for the rounded problem is
feasible for the real one: the selected cost never exceeds the budget.

Rounding up costs less than one unit per selected item, so the rounded optimum
is at least the float optimum for the budget ``B - K * resolution``, where
``K`` is the largest number of items that fit in ``B`` together. On average
each selected item wastes half a unit, i.e. about ``n_sel / (2 * units)`` of
the budget, and the relative utility loss is a fraction of that. Measured with
the default ``units = 4096`` against the exact float optimum (costs ~ U[1, 10],
budget 10-30 % of the total cost, lognormal utilities; see
``tests/policies/test_knapsack.py``): 0.15-0.4 % at N = 200, 0.5-1 % at
N = 500, 1-2 % at N = 1,000 and 2-4 % at N = 2,000 -- consistently
``0.2-0.33 * n_sel / units``. Once ``B / units`` approaches the typical cost
(N of order ``units`` and above) the loss becomes large; raise ``units`` for
such instances -- time and memory grow linearly in it.
``info["rounding_bound"]`` gives an a-posteriori upper bound on the loss of a
particular call.

The keep table used for backtracking is bit-packed into ``uint64`` words
(``N * (W + 1) / 8`` bytes: about 51 MB for 100,000 items at 4,096 units), the
value table is a single row of ``W + 1`` floats.

Pre-filtering (exact)
---------------------
* items with ``value <= 0`` are never selected (they cannot increase the value);
* items with ``cost > B`` are never selected (infeasible on their own);
* items with ``cost <= 0`` (i.e. zero) and ``value > 0`` are always selected
  (they increase the value for free);
* if the remaining items fit the budget together, all of them are taken and no
  DP runs -- that is the optimum of the real problem, hence at least the rounded
  optimum;
* otherwise the DP runs on the remaining items only, in their original order.

None of these rules can exclude an item from some optimal selection of the
rounded problem unless an equally good selection without it exists, so the
result is exact for the rounded problem (or better, in the all-fit case).

Tie-breaking
------------
Deterministic. Zero-value items are never taken, zero-cost positive items
always. Among DP-optimal selections, items are decided from the last (highest
index) to the first, and an item is taken only if taking it is *strictly*
better than leaving it out given the decisions already made -- i.e. ties are
resolved in favour of lower-index items. ("Equal" means equal float sums, so
ties between utilities that add up differently can be decided by round-off.)

Why hand-written
----------------
OR-Tools' ``KnapsackSolver`` is used as a test oracle only: on the same rounded
instances its dynamic programming solver is 3-4x slower at N = 100, ~35x at
N = 900 and ~180x at N = 5,000 (``benchmarks/bench_knapsack.py``; 0.45 ms,
4 ms, 21 ms for this solver; 0.4 s at N = 100,000), and its branch-and-bound
solver blows up on tied utilities, which are common here (many messages share
the same utility).

Benchmark rounding loss at the default units (budget 20 %): 0.06 % at
N = 100, 1.3 % at N = 900, 6.7 % at N = 5,000, 22 % at N = 20,000.
"""

from __future__ import annotations

import math
from fractions import Fraction
from numbers import Integral
from typing import Any

import numba as nb
import numpy as np

__all__ = ["solve", "round_costs", "fractional_upper_bound", "DEFAULT_UNITS"]

DEFAULT_UNITS = 4096

_SPLIT = 134217729.0  # 2**27 + 1, Veltkamp splitting constant for float64


# ---------------------------------------------------------------------------
# exact float helpers
# ---------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def _two_prod(a: float, b: float) -> tuple[float, float]:
    """Dekker's error-free product: ``a * b == p + e`` exactly (no overflow)."""
    p = a * b
    t = _SPLIT * a
    a_hi = t - (t - a)
    a_lo = a - a_hi
    t = _SPLIT * b
    b_hi = t - (t - b)
    b_lo = b - b_hi
    e = ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo
    return p, e


@nb.njit(cache=True, inline="always")
def _prod_ge(a: float, b: float, c: float) -> bool:
    """``a * b >= c`` in exact arithmetic, for positive finite a, b, c."""
    p, e = _two_prod(a, b)
    if p > 2.0 * c:
        return True
    if 2.0 * p < c:
        return False
    # c / 2 <= p <= 2 c: p - c is exact (Sterbenz), and rounding keeps the sign.
    return (p - c) + e >= 0.0


@nb.njit(cache=True)
def _round_up_units(costs: np.ndarray, resolution: float) -> np.ndarray:
    """Smallest integer ``w >= 1`` with ``w * resolution >= c`` exactly, per cost."""
    out = np.empty(costs.shape[0], dtype=np.int64)
    for i in range(costs.shape[0]):
        c = costs[i]
        w = max(1.0, math.ceil(c / resolution))
        while not _prod_ge(w, resolution, c):
            w += 1.0
        while w > 1.0 and _prod_ge(w - 1.0, resolution, c):
            w -= 1.0
        out[i] = np.int64(w)
    return out


def _safe_resolution(budget: float, units: int) -> float:
    """Float ``r`` at (or just below) ``budget / units`` with ``units * r <= budget`` exactly."""
    r = budget / units
    while Fraction(units) * Fraction(r) > Fraction(budget):
        r = math.nextafter(r, 0.0)
    return r


def _rounding(costs: np.ndarray, budget: float, units: int) -> tuple[np.ndarray, float]:
    """Integer weights of positive ``costs`` and the resolution (see :func:`round_costs`).

    Works on costs and budget scaled by a power of two (exact) so that the
    budget lies in [0.5, 1): no overflow or underflow in the exact products
    whatever the magnitude of the inputs.
    """
    exp = math.frexp(budget)[1]
    b_s = math.ldexp(budget, -exp)
    with np.errstate(over="ignore"):  # inf only for costs far above the budget
        c_s = np.ldexp(costs, -exp)
    r_s = _safe_resolution(b_s, units)
    weights = np.full(costs.shape[0], units + 1, dtype=np.int64)
    inside = c_s <= b_s  # cost > budget: never feasible, weight units + 1
    # Capping at `units`: r may sit an ulp below budget / units, which could push
    # an item costing (almost) exactly the budget to units + 1; such an item is
    # feasible on its own, and weight `units` keeps it alone in any
    # rounded-feasible set.
    weights[inside] = np.minimum(_round_up_units(c_s[inside], r_s), units)
    return weights, math.ldexp(r_s, exp)


def _sum_le(costs: np.ndarray, budget: float) -> bool:
    """Exact ``sum(costs) <= budget`` (fast path via the correctly rounded fsum)."""
    total = math.fsum(costs.tolist())
    if total != budget:
        return total < budget
    return sum((Fraction(c) for c in costs.tolist()), Fraction(0)) <= Fraction(budget)


# ---------------------------------------------------------------------------
# DP kernel
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def _dp_select(values: np.ndarray, weights: np.ndarray, capacity: int) -> np.ndarray:
    """Exact 0/1 knapsack on integer weights; bit-packed keep table, ties -> low index."""
    n = values.shape[0]
    n_words = (capacity >> 6) + 1
    keep = np.zeros((n, n_words), dtype=np.uint64)
    best = np.zeros(capacity + 1, dtype=np.float64)  # best[j]: max value, cost <= j
    one = np.uint64(1)
    for i in range(n):
        w = weights[i]
        v = values[i]
        row = keep[i]
        # Descending j so best[j - w] still refers to items < i.  Words are
        # assembled in a register and written once.
        j = capacity
        while j >= w:
            word_idx = j >> 6
            lo = max(word_idx << 6, w)
            acc = np.uint64(0)
            while j >= lo:
                cand = best[j - w] + v
                if cand > best[j]:
                    best[j] = cand
                    acc |= one << np.uint64(j & 63)
                j -= 1
            row[word_idx] = acc
    selected = np.zeros(n, dtype=np.bool_)
    j = capacity
    for i in range(n - 1, -1, -1):
        if (keep[i, j >> 6] >> np.uint64(j & 63)) & one:
            selected[i] = True
            j -= weights[i]
    return selected


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------


def _check_inputs(
    values: Any, costs: Any, budget: Any, units: Any
) -> tuple[np.ndarray, np.ndarray, float, int]:
    v = np.asarray(values, dtype=np.float64)
    c = np.asarray(costs, dtype=np.float64)
    if v.ndim != 1:
        raise ValueError(f"values must be a 1-D array, got shape {v.shape}")
    if c.shape != v.shape:
        raise ValueError(f"costs must have the same shape as values {v.shape}, got shape {c.shape}")
    if not np.all(np.isfinite(v)):
        bad = int(np.flatnonzero(~np.isfinite(v))[0])
        raise ValueError(f"values must be finite, got values[{bad}] = {v[bad]}")
    if not np.all(np.isfinite(c)):
        bad = int(np.flatnonzero(~np.isfinite(c))[0])
        raise ValueError(f"costs must be finite, got costs[{bad}] = {c[bad]}")
    if np.any(c < 0):
        bad = int(np.flatnonzero(c < 0)[0])
        raise ValueError(f"costs must be >= 0, got costs[{bad}] = {c[bad]}")
    try:
        b = float(budget)
    except (TypeError, ValueError):
        raise ValueError(f"budget must be a finite number >= 0, got {budget!r}") from None
    if not math.isfinite(b) or b < 0:
        raise ValueError(f"budget must be a finite number >= 0, got {budget!r}")
    if isinstance(units, bool) or not isinstance(units, Integral) or units < 1:
        raise ValueError(f"units must be an integer >= 1, got {units!r}")
    return v, c, b, int(units)


# ---------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------


def round_costs(
    costs: np.ndarray, budget: float, units: int = DEFAULT_UNITS
) -> tuple[np.ndarray, float]:
    """Integer weights and resolution exactly as :func:`solve` rounds them.

    Returns ``(weights, resolution)`` with ``units * resolution <= budget`` and
    ``weights[i]`` the smallest integer ``>= 1`` such that
    ``weights[i] * resolution >= costs[i]`` in exact arithmetic (``0`` for zero
    costs), capped at ``units`` for costs ``<= budget`` (the cap only matters
    for a cost within float round-off of the budget; such an item fills the
    whole capacity, so it is alone in any rounded-feasible set and feasible).
    Costs above the budget get weights ``> units``. The rounded problem is:
    maximise ``sum(values[sel])`` subject to ``sum(weights[sel]) <= units``.
    Requires ``budget > 0``.
    """
    c = np.asarray(costs, dtype=np.float64)
    _, c, b, units = _check_inputs(np.zeros_like(c), c, budget, units)
    if b <= 0:
        raise ValueError(f"budget must be > 0 to round costs, got {budget!r}")
    weights = np.zeros(c.shape[0], dtype=np.int64)
    pos = c > 0
    weights[pos], res = _rounding(c[pos], b, units)
    return weights, res


def fractional_upper_bound(values: np.ndarray, costs: np.ndarray, budget: float) -> float:
    """Optimum of the LP relaxation (Dantzig bound) of the float problem.

    An upper bound on the value of any selection with ``sum(costs) <= budget``.
    """
    v, c, b, _ = _check_inputs(values, costs, budget, 1)
    keep = (v > 0) & (c <= b)
    free = keep & (c <= 0)
    total = float(v[free].sum())
    rest = keep & ~free
    v, c = v[rest], c[rest]
    with np.errstate(over="ignore"):
        density = v / c
    order = np.lexsort((c, -density))  # by density, descending
    cum = np.cumsum(c[order])
    k = int(np.searchsorted(cum, b, side="right"))
    total += float(v[order[:k]].sum())
    if k < order.size:
        spent = float(cum[k - 1]) if k > 0 else 0.0
        total += float(v[order[k]]) * (b - spent) / float(c[order[k]])
    return total


def solve(
    values: np.ndarray,
    costs: np.ndarray,
    budget: float,
    *,
    units: int = DEFAULT_UNITS,
    return_info: bool = False,
) -> np.ndarray | tuple[np.ndarray, dict[str, Any]]:
    """Choose items maximising ``sum(values[sel])`` with ``sum(costs[sel]) <= budget``.

    Parameters
    ----------
    values, costs:
        1-D arrays of equal length: utility (any finite float) and bandwidth
        (finite, ``>= 0``) of each candidate message.
    budget:
        Bandwidth budget, finite and ``>= 0``. With ``budget == 0`` only
        zero-cost items of positive value are selected.
    units:
        Number of integer cost units the budget is divided into (the DP
        capacity). Time is ``O(N * units)``, memory ``N * units / 8`` bytes.
    return_info:
        Also return a dict with ``value`` (total selected utility), ``cost``
        (total selected cost), ``n_units`` (DP capacity actually used, 0 if no
        DP ran), ``resolution`` (bandwidth per unit, ``nan`` if budget is 0),
        ``n_items_dp`` (items passed to the DP after pre-filtering) and
        ``rounding_bound`` (upper bound on how much the returned value can fall
        short of the exact float optimum: LP-relaxation bound minus value; 0 if
        no DP ran).

    Returns
    -------
    A boolean mask of the selected items (and the info dict if requested).
    The result is an exact optimum of the rounded problem described in the
    module docstring; ties are broken towards lower indices.
    """
    v, c, b, units = _check_inputs(values, costs, budget, units)
    n = v.shape[0]
    selected = np.zeros(n, dtype=bool)

    positive = v > 0
    free = positive & (c <= 0)
    selected[free] = True
    cand = np.flatnonzero(positive & (c > 0) & (c <= b))

    resolution = b / units if b > 0 else math.nan
    n_units = 0
    n_items_dp = 0
    ran_dp = False
    if cand.size and _sum_le(c[cand], b):
        selected[cand] = True
    elif cand.size:
        weights, resolution = _rounding(c[cand], b, units)
        if cand.size:
            n_units = int(min(units, int(weights.sum())))
            n_items_dp = int(cand.size)
            ran_dp = True
            chosen = _dp_select(np.ascontiguousarray(v[cand]), weights, n_units)
            selected[cand[chosen]] = True

    if not return_info:
        return selected
    value = float(v[selected].sum())
    info: dict[str, Any] = {
        "value": value,
        "cost": math.fsum(c[selected].tolist()),
        "n_units": n_units,
        "resolution": resolution,
        "n_items_dp": n_items_dp,
        "rounding_bound": (max(0.0, fractional_upper_bound(v, c, b) - value) if ran_dp else 0.0),
    }
    return selected, info
