"""Exact 0/1 and multiple-choice knapsacks for the communication selectors.

Each communication cycle a selector chooses which (sender, receiver, subject) observation
messages to send: item ``i`` has utility ``values[i]`` and bandwidth ``costs[i]``, and the
selected bandwidth must not exceed the budget ``B``.

* :func:`solve` maximises ``sum(values[sel])`` subject to ``sum(costs[sel]) <= B`` (0/1
  knapsack, iKnap);
* :func:`solve_mc` does the same with at most one item per group (multiple-choice knapsack,
  MCKP: ``iknap_mc`` and ``aoi`` send at most one message per (receiver, worker));
* :func:`greedy` is the classic ratio greedy with the best-single-item fix (a 1/2
  approximation, the ``greedy_ratio`` selector).

Exact arithmetic on the costs
-----------------------------
Costs and budget are finite non-negative floats, i.e. dyadic rationals ``M * 2**e``. All of
them are rescaled *exactly* to integers in units of the smallest ``2**e`` that occurs (the
lowest set bit over all candidate costs), and the budget is floored to that unit, so every
feasibility and dominance test is an exact integer comparison: no grid rounding, a selection
whose real cost equals the budget is found, and a returned selection never exceeds the budget
in exact arithmetic (``math.fsum`` of the selected costs is ``<= B`` too, fsum being correctly
rounded). The integers are held in two signed 62-bit limbs (sums up to ``2**122``: costs
spanning about ``2**60`` in ratio at ``N = 10**4``, far more than any bandwidth model needs).
Outside that range -- costs like ``1e-300`` next to ``40`` -- an exact pure-Python Pareto DP over
Python integers takes over (:func:`_solve_mc_exact_py`, slow but exact).

Values are summed in float64: the optimum is exact up to the round-off of value sums (exact
for integer-valued utilities below ``2**53``).

Method (core-based, after Pisinger)
-----------------------------------
Both problems go through one kernel, the 0/1 knapsack as an MCKP of singleton groups
{nothing, item}:

1. **Reduction** (exact): items with ``value <= 0`` or ``cost > B`` are dropped; within a
   group, an item that costs at least as much as another (or as "nothing") and is worth no
   more is dominated (Sinha & Zoltners 1979). In the 0/1 problem a zero-cost item of positive
   value is always taken; in the MCKP it replaces "nothing" as its group's cheapest choice.
2. **LP relaxation** (Dantzig 1957; Sinha & Zoltners 1979 for the MCKP): the upper convex hull
   of each group's (cost, value) points; hull increments are taken greedily by slope until the
   *break* increment does not fit. Its slope ``g*`` is the LP multiplier, the integral part of
   the LP solution is the *base* solution, and continuing greedily past the break gives the
   first incumbent (the classic greedy, for the 0/1 problem). If every increment fits, the
   base solution is optimal and nothing else runs.
3. **Core expansion** (Pisinger 1995 "A minimal algorithm for the multiple-choice knapsack
   problem", 1997 "A minimal algorithm for the 0-1 knapsack problem", minknap): groups are
   added to a *core* in order of how close their hull slopes around the base choice are to
   ``g*`` (the break group first; for the 0/1 problem this alternates outwards from the break
   item as in minknap). The core is solved by dynamic programming over (weight, value) states
   -- Nemhauser & Ullmann (1969) Pareto lists: states sorted by weight, a state is dropped if
   another weighs no more and is worth at least as much (identical states collapse, which is
   what keeps heavily tied instances small). Groups outside the core stay at their base choice.
4. **Bounds**: a choice ``j`` of group ``k`` is never tried if the Lagrangian bound
   ``P0 + (v_j - v_base) + g* (C - W0 - (c_j - c_base))`` does not exceed the incumbent;
   a state ``(w, p)`` is fathomed unless ``p + (C - w) * g_up > z`` (for ``w <= C``;
   ``g_up`` = largest hull slope upwards among the groups not yet in the core) or
   ``p - (w - C) * g_down > z`` (for ``w > C``; ``g_down`` = smallest downward slope) -- the
   minknap bounds, valid by concavity of each group's hull. The search ends when no state is
   left or every group has been through the core; the incumbent is then optimal.

Tie-breaking
------------
Deterministic: the result is a function of the input arrays only (no randomness, no timing).
Among selections of equal value (equal float sums) the first one proved optimal is returned:
the greedy solution if nothing beats it strictly; otherwise, in the core DP, a state that
keeps a group's base choice wins over an equal (weight, value) state that changes it, and
among changes the cheaper choice of the group wins. Items are ordered by decreasing
``value / cost`` with ties broken by lower index (for :func:`solve_mc`, by group id, then
cost, then index), so among identical items the lower indices are preferred. An optimum of
minimal cost is *not* guaranteed (a state that can only tie the incumbent is fathomed).

Why hand-written
----------------
OR-Tools' ``KnapsackSolver`` is integer-only, has no multiple-choice variant, and its branch
and bound can blow up on tied utilities; it serves as a test oracle and speed reference
(``benchmarks/bench_knapsack.py``).
"""

from __future__ import annotations

import math
import warnings
from fractions import Fraction
from numbers import Integral
from typing import Any, Literal, overload

import numba as nb
import numpy as np

__all__ = [
    "solve",
    "solve_mc",
    "best_per_group",
    "greedy",
    "fractional_upper_bound",
    "round_costs",
    "DEFAULT_UNITS",
]

#: Default cost grid of :func:`round_costs` (gridded instances for integer-weight DP solvers).
DEFAULT_UNITS = 4096

_LIMB = 62
_BASE = 1 << _LIMB
_MASK = _BASE - 1
_F_BASE = float(_BASE)
_MAX_BITS = 122  # every state weight stays below 2**122: no limb overflow

# kernel status codes
_OK = 0
_OVERFLOW = 1  # costs span too many binary orders of magnitude: pure-Python fallback

# stats slots returned by the kernel
_ST_VALUE, _ST_LP, _ST_ITEMS, _ST_CORE, _ST_STATES, _ST_METHOD = 0, 1, 2, 3, 4, 5
_METHODS = ("empty", "all_fit", "greedy", "core", "exact_fallback")


# ---------------------------------------------------------------------------
# two-limb integers: x = hi * 2**62 + lo, 0 <= lo < 2**62, hi signed
# ---------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def _add(ah: int, al: int, bh: int, bl: int) -> tuple[int, int]:
    lo = al + bl
    return ah + bh + (lo >> _LIMB), lo & _MASK


@nb.njit(cache=True, inline="always")
def _sub(ah: int, al: int, bh: int, bl: int) -> tuple[int, int]:
    lo = al - bl
    hi = ah - bh
    if lo < 0:
        lo += _BASE
        hi -= 1
    return hi, lo


@nb.njit(cache=True, inline="always")
def _le(ah: int, al: int, bh: int, bl: int) -> bool:
    return ah < bh or (ah == bh and al <= bl)


@nb.njit(cache=True, inline="always")
def _lt(ah: int, al: int, bh: int, bl: int) -> bool:
    return ah < bh or (ah == bh and al < bl)


@nb.njit(cache=True, inline="always")
def _limbs_to_float(h: int, l: int) -> float:
    return float(h) * _F_BASE + float(l)


@nb.njit(cache=True, inline="always")
def _diff_f(ah: int, al: int, bh: int, bl: int) -> float:
    """``float(a - b)``."""
    h, l = _sub(ah, al, bh, bl)
    return float(h) * _F_BASE + float(l)


@nb.njit(cache=True, inline="always")
def _bitlen(x: int) -> int:
    n = 0
    while x > 0:
        x >>= 1
        n += 1
    return n


@nb.njit(cache=True, inline="always")
def _mant_exp(x: float) -> tuple[int, int]:
    """``x = M * 2**e`` with odd integer ``M < 2**53`` (``x > 0`` finite)."""
    if x == 0.0:
        return 0, 0
    m, e = math.frexp(x)
    mi = np.int64(math.ldexp(m, 53))
    e -= 53
    while (mi & 1) == 0:
        mi >>= 1
        e += 1
    return mi, e  # type: ignore[return-value]  # numba: mi is an int64 scalar


@nb.njit(cache=True, inline="always")
def _limbs(m: int, shift: int) -> tuple[int, int]:
    """Limbs of ``m * 2**shift`` for ``0 <= m < 2**53``, ``shift >= 0`` (result < 2**122)."""
    if shift >= _LIMB:
        return m << (shift - _LIMB), 0
    keep = _LIMB - shift  # low bits of m that stay in the low limb
    hi = m >> keep
    lo = (m & ((1 << keep) - 1)) << shift
    return hi, lo


# ---------------------------------------------------------------------------
# validation (inside numba: one pass, no temporaries)
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def _first_bad(values: np.ndarray, costs: np.ndarray) -> tuple[int, int]:
    """(code, index): 0 ok, 1 value not finite, 2 cost not finite, 3 cost < 0."""
    for i in range(values.shape[0]):
        if not math.isfinite(values[i]):
            return 1, i
        if not math.isfinite(costs[i]):
            return 2, i
        if costs[i] < 0.0:
            return 3, i
    return 0, -1


# ---------------------------------------------------------------------------
# the core kernel (MCKP; the 0/1 problem as singleton groups)
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def _grow_i(a: np.ndarray, need: int) -> np.ndarray:
    if need <= a.shape[0]:
        return a
    out = np.empty(max(need, 2 * a.shape[0]), dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


@nb.njit(cache=True)
def _grow_f(a: np.ndarray, need: int) -> np.ndarray:
    if need <= a.shape[0]:
        return a
    out = np.empty(max(need, 2 * a.shape[0]), dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


@nb.njit(cache=True)
def _solve_mckp(
    g_start: np.ndarray,
    alt_item: np.ndarray,
    alt_hi: np.ndarray,
    alt_lo: np.ndarray,
    alt_v: np.ndarray,
    c_hi: int,
    c_lo: int,
    v_free: float,
    stats: np.ndarray,
) -> np.ndarray:
    """Exact MCKP over groups of Pareto-sorted alternatives; returns the chosen alt per group.

    Group ``g`` owns alternatives ``g_start[g] .. g_start[g + 1] - 1`` sorted by increasing
    weight *and* strictly increasing value (dominance already removed); the first one is the
    group's cheapest choice ("nothing" or a free item). Weights are exact two-limb integers,
    the capacity is ``(c_hi, c_lo)``. ``v_free`` is value outside the groups (0/1 free items).
    """
    n_groups = g_start.shape[0] - 1
    n_alt = alt_item.shape[0]
    alt_group = np.empty(n_alt, dtype=np.int64)
    alt_wf = np.empty(n_alt, dtype=np.float64)
    for g in range(n_groups):
        for j in range(g_start[g], g_start[g + 1]):
            alt_group[j] = g
            alt_wf[j] = _limbs_to_float(alt_hi[j], alt_lo[j])
    cap_f = _limbs_to_float(c_hi, c_lo)

    # --- upper convex hull per group (monotone chain) and its increments -----------------
    hull = np.empty(n_alt, dtype=np.int64)
    h_start = np.empty(n_groups + 1, dtype=np.int64)
    nh = 0
    for g in range(n_groups):
        h_start[g] = nh
        first = nh
        for j in range(g_start[g], g_start[g + 1]):
            while nh - first >= 2:
                a = hull[nh - 2]
                b = hull[nh - 1]
                # pop b if it is on or below the segment a -> j
                lhs = (alt_v[b] - alt_v[a]) * (alt_wf[j] - alt_wf[a])
                rhs = (alt_v[j] - alt_v[a]) * (alt_wf[b] - alt_wf[a])
                if lhs <= rhs:
                    nh -= 1
                else:
                    break
            hull[nh] = j
            nh += 1
    h_start[n_groups] = nh
    n_inc = nh - n_groups
    inc_from = np.empty(n_inc, dtype=np.int64)
    inc_to = np.empty(n_inc, dtype=np.int64)
    inc_slope = np.empty(n_inc, dtype=np.float64)
    k = 0
    for g in range(n_groups):
        for q in range(h_start[g], h_start[g + 1] - 1):
            a = hull[q]
            b = hull[q + 1]
            inc_from[k] = a
            inc_to[k] = b
            inc_slope[k] = (alt_v[b] - alt_v[a]) / (alt_wf[b] - alt_wf[a])
            k += 1
    order = np.argsort(-inc_slope, kind="mergesort")

    # --- LP relaxation: base solution, break slope g*, greedy incumbent -------------------
    base = np.empty(n_groups, dtype=np.int64)
    for g in range(n_groups):
        base[g] = g_start[g]
    w_hi = 0
    w_lo = 0
    for g in range(n_groups):  # cheapest choices: weight 0 or free
        w_hi, w_lo = _add(w_hi, w_lo, alt_hi[base[g]], alt_lo[base[g]])
    p0 = v_free
    for g in range(n_groups):
        p0 += alt_v[base[g]]
    brk = -1
    for r in range(n_inc):
        i = order[r]
        a = inc_from[i]
        b = inc_to[i]
        dh, dl = _sub(alt_hi[b], alt_lo[b], alt_hi[a], alt_lo[a])
        nh_, nl_ = _add(w_hi, w_lo, dh, dl)
        if _le(nh_, nl_, c_hi, c_lo):
            base[alt_group[a]] = b
            w_hi, w_lo = nh_, nl_
            p0 += alt_v[b] - alt_v[a]
        else:
            brk = r
            break
    stats[2] = n_alt - n_groups
    if brk < 0:  # everything fits: each group at its most valuable choice
        stats[0] = p0
        stats[1] = p0
        stats[5] = 1
        return base
    gstar = inc_slope[order[brk]]
    left_f = _diff_f(c_hi, c_lo, w_hi, w_lo)
    stats[1] = p0 + left_f * gstar  # LP bound
    w0_hi, w0_lo = w_hi, w_lo
    w0_f = _limbs_to_float(w0_hi, w0_lo)

    best = base.copy()  # greedy incumbent
    z = p0
    gh, gl = w_hi, w_lo
    for r in range(brk + 1, n_inc):
        i = order[r]
        a = inc_from[i]
        b = inc_to[i]
        g = alt_group[a]
        if best[g] != a:
            continue
        dh, dl = _sub(alt_hi[b], alt_lo[b], alt_hi[a], alt_lo[a])
        nh_, nl_ = _add(gh, gl, dh, dl)
        if _le(nh_, nl_, c_hi, c_lo):
            best[g] = b
            gh, gl = nh_, nl_
            z += alt_v[b] - alt_v[a]
    stats[5] = 2

    # --- slopes around the base choice, core order ----------------------------------------
    up = np.zeros(n_groups)
    down = np.full(n_groups, np.inf)
    for i in range(n_inc):
        g = alt_group[inc_from[i]]
        if inc_from[i] == base[g]:
            up[g] = inc_slope[i]
        if inc_to[i] == base[g]:
            down[g] = inc_slope[i]
    key = np.empty(n_groups)
    gs = max(gstar, 5e-324)  # g* can underflow to 0 with subnormal values
    for g in range(n_groups):
        ku = up[g] / gs
        kd = gs / down[g] if down[g] > 0.0 else np.inf  # a zero slope (values that
        # underflow to equal): the IEEE quotient, which numba's error model would raise on
        key[g] = -max(ku, kd)
    key[alt_group[inc_from[order[brk]]]] = -np.inf  # the break group first
    corder = np.argsort(key, kind="mergesort")
    suf_up = np.zeros(n_groups + 1)
    suf_down = np.full(n_groups + 1, np.inf)
    for r in range(n_groups - 1, -1, -1):
        g = corder[r]
        suf_up[r] = max(suf_up[r + 1], up[g])
        suf_down[r] = min(suf_down[r + 1], down[g])

    # --- value grid: if every value is a multiple of q, so is every total -----------------
    # A state then has to promise at least z + q to be worth keeping; fathoming at
    # ub < z + q / 2 leaves a margin for the round-off of the value sums.
    dz = 0.0
    q = np.inf  # type: ignore[assignment]  # numba: one name, two SSA versions
    vtot = v_free
    for j in range(n_alt):
        if alt_v[j] > 0.0:
            q = min(q, alt_v[j])
            vtot += alt_v[j]
    if q < np.inf and vtot <= q * 2.0**31:
        grid = True
        for j in range(n_alt):
            r = alt_v[j] / q
            if abs(r - np.round(r)) > 1e-12 * max(1.0, r):
                grid = False
                break
        if v_free != 0.0:
            r = v_free / q  # type: ignore[assignment]  # numba: one name, two SSA versions
            if abs(r - np.round(r)) > 1e-12 * max(1.0, r):
                grid = False
        if grid:
            dz = 0.5 * q

    # --- core DP over Pareto lists ---------------------------------------------------------
    # records: state history (parent record, alternative chosen); record 0 is the base
    rec_par = np.empty(256, dtype=np.int64)
    rec_alt = np.empty(256, dtype=np.int64)
    rec_par[0] = -1
    rec_alt[0] = -1
    n_rec = 1
    # current list (sorted by weight, strictly increasing value)
    L_hi = np.empty(64, dtype=np.int64)
    L_lo = np.empty(64, dtype=np.int64)
    L_p = np.empty(64, dtype=np.float64)
    L_id = np.empty(64, dtype=np.int64)
    L_hi[0] = w0_hi
    L_lo[0] = w0_lo
    L_p[0] = p0
    L_id[0] = 0
    nL = 1
    # merge buffers: accumulator A, child list B, output O (id >= 0 existing record,
    # else pending: parent record = par, alternative = alt)
    cap_buf = 64
    A_hi = np.empty(cap_buf, dtype=np.int64)
    A_lo = np.empty(cap_buf, dtype=np.int64)
    A_p = np.empty(cap_buf)
    A_par = np.empty(cap_buf, dtype=np.int64)
    A_alt = np.empty(cap_buf, dtype=np.int64)
    B_hi = np.empty(cap_buf, dtype=np.int64)
    B_lo = np.empty(cap_buf, dtype=np.int64)
    B_p = np.empty(cap_buf)
    B_par = np.empty(cap_buf, dtype=np.int64)
    O_hi = np.empty(cap_buf, dtype=np.int64)
    O_lo = np.empty(cap_buf, dtype=np.int64)
    O_p = np.empty(cap_buf)
    O_par = np.empty(cap_buf, dtype=np.int64)
    O_alt = np.empty(cap_buf, dtype=np.int64)
    surv = np.empty(n_alt, dtype=np.int64)
    inc_rec = -1  # record of the incumbent if the DP found it
    n_layers = 0
    slack0 = cap_f - w0_f

    for r in range(n_groups):
        if nL == 0:
            break
        g = corder[r]
        bj = base[g]
        ns = 0
        for j in range(g_start[g], g_start[g + 1]):
            if j == bj:
                continue
            dv = alt_v[j] - alt_v[bj]
            ub = p0 + dv + gstar * (slack0 - (alt_wf[j] - alt_wf[bj]))
            if ub > z + dz:
                surv[ns] = j
                ns += 1
        if ns == 0:
            continue
        n_layers += 1
        gu = suf_up[r + 1]
        gd = suf_down[r + 1]
        need = nL
        if need > A_hi.shape[0]:
            A_hi = _grow_i(A_hi, need)
            A_lo = _grow_i(A_lo, need)
            A_p = _grow_f(A_p, need)
            A_par = _grow_i(A_par, need)
            A_alt = _grow_i(A_alt, need)
        # accumulator := current list (base choice kept), filtered by the new bounds
        nA = 0
        for q in range(nL):
            h = L_hi[q]
            lo = L_lo[q]
            p = L_p[q]
            if _le(h, lo, c_hi, c_lo):
                ub = p + _diff_f(c_hi, c_lo, h, lo) * gu
            elif gd == np.inf:
                continue
            else:
                ub = p - _diff_f(h, lo, c_hi, c_lo) * gd
            if ub > z + dz:
                A_hi[nA] = h
                A_lo[nA] = lo
                A_p[nA] = p
                A_par[nA] = L_id[q]
                A_alt[nA] = -1
                nA += 1
        for s in range(ns):
            j = surv[s]
            dh, dl = _sub(alt_hi[j], alt_lo[j], alt_hi[bj], alt_lo[bj])
            dv = alt_v[j] - alt_v[bj]
            if nL > B_hi.shape[0]:
                B_hi = _grow_i(B_hi, nL)
                B_lo = _grow_i(B_lo, nL)
                B_p = _grow_f(B_p, nL)
                B_par = _grow_i(B_par, nL)
            nB = 0
            for q in range(nL):
                h, lo = _add(L_hi[q], L_lo[q], dh, dl)
                p = L_p[q] + dv
                if _le(h, lo, c_hi, c_lo):
                    ub = p + _diff_f(c_hi, c_lo, h, lo) * gu
                elif gd == np.inf:
                    continue
                else:
                    ub = p - _diff_f(h, lo, c_hi, c_lo) * gd
                if ub > z + dz:
                    B_hi[nB] = h
                    B_lo[nB] = lo
                    B_p[nB] = p
                    B_par[nB] = L_id[q]
                    nB += 1
            if nB == 0:
                continue
            need = nA + nB
            if need > O_hi.shape[0]:
                O_hi = _grow_i(O_hi, need)
                O_lo = _grow_i(O_lo, need)
                O_p = _grow_f(O_p, need)
                O_par = _grow_i(O_par, need)
                O_alt = _grow_i(O_alt, need)
            # dominance merge of A and B into O (ties: A wins)
            ia = 0
            ib = 0
            nO = 0
            last = -np.inf
            while ia < nA or ib < nB:
                take_a = False
                if ib >= nB:
                    take_a = True
                elif ia < nA:
                    if _lt(A_hi[ia], A_lo[ia], B_hi[ib], B_lo[ib]):
                        take_a = True
                    elif A_hi[ia] == B_hi[ib] and A_lo[ia] == B_lo[ib]:
                        if A_p[ia] >= B_p[ib]:
                            take_a = True
                        else:
                            ia += 1  # same weight, B worth more: A is dominated
                            continue
                if take_a:
                    if A_p[ia] > last:
                        O_hi[nO] = A_hi[ia]
                        O_lo[nO] = A_lo[ia]
                        O_p[nO] = A_p[ia]
                        O_par[nO] = A_par[ia]
                        O_alt[nO] = A_alt[ia]
                        last = A_p[ia]
                        nO += 1
                    ia += 1
                else:
                    if B_p[ib] > last:
                        O_hi[nO] = B_hi[ib]
                        O_lo[nO] = B_lo[ib]
                        O_p[nO] = B_p[ib]
                        O_par[nO] = B_par[ib]
                        O_alt[nO] = j
                        last = B_p[ib]
                        nO += 1
                    ib += 1
            # O becomes the accumulator
            A_hi, O_hi = O_hi, A_hi
            A_lo, O_lo = O_lo, A_lo
            A_p, O_p = O_p, A_p
            A_par, O_par = O_par, A_par
            A_alt, O_alt = O_alt, A_alt
            nA = nO
        # accumulator -> current list, with records for the new states
        if nA > L_hi.shape[0]:
            L_hi = _grow_i(L_hi, nA)
            L_lo = _grow_i(L_lo, nA)
            L_p = _grow_f(L_p, nA)
            L_id = _grow_i(L_id, nA)
        n_new = 0
        for q in range(nA):
            if A_alt[q] >= 0:
                n_new += 1
        if n_rec + n_new > rec_par.shape[0]:
            rec_par = _grow_i(rec_par, n_rec + n_new)
            rec_alt = _grow_i(rec_alt, n_rec + n_new)
        best_q = -1
        for q in range(nA):
            L_hi[q] = A_hi[q]
            L_lo[q] = A_lo[q]
            L_p[q] = A_p[q]
            if A_alt[q] >= 0:
                rec_par[n_rec] = A_par[q]
                rec_alt[n_rec] = A_alt[q]
                L_id[q] = n_rec
                n_rec += 1
            else:
                L_id[q] = A_par[q]
            if _le(A_hi[q], A_lo[q], c_hi, c_lo):
                best_q = q  # last feasible = most valuable feasible
        nL = nA
        if best_q >= 0 and L_p[best_q] > z:
            z = L_p[best_q]
            inc_rec = L_id[best_q]
            stats[5] = 3

    stats[3] = n_layers
    stats[4] = n_rec
    stats[0] = z
    if inc_rec < 0:
        return best
    choice = base.copy()
    rr = inc_rec
    while rr > 0:
        j = rec_alt[rr]
        choice[alt_group[j]] = j
        rr = rec_par[rr]
    return choice


# ---------------------------------------------------------------------------
# front ends: build groups of alternatives with exact integer weights
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def _scale(costs: np.ndarray, idx: np.ndarray, budget: float) -> tuple[
        np.ndarray, np.ndarray, int, int, bool]:
    """Exact integer weights (two limbs) of ``costs[idx]`` (all in (0, budget]) and capacity.

    The unit is ``2**E`` with ``E`` the lowest exponent of any set bit of those costs; the
    capacity is ``floor(budget / 2**E)``. Returns ``ok = False`` if a sum could reach 2**122.
    """
    n = idx.shape[0]
    ms = np.empty(n, dtype=np.int64)
    es = np.empty(n, dtype=np.int64)
    e_min = 1 << 40
    for k in range(n):
        m, e = _mant_exp(costs[idx[k]])
        ms[k] = m
        es[k] = e
        e_min = min(e_min, e)
    hi = np.zeros(n, dtype=np.int64)
    lo = np.zeros(n, dtype=np.int64)
    mb, eb = _mant_exp(budget)
    shift = eb - e_min
    if shift >= 0:
        bits = _bitlen(mb) + shift
        if bits + _bitlen(n + 1) > _MAX_BITS:
            return hi, lo, 0, 0, False
        c_hi, c_lo = _limbs(mb, shift)
    else:
        c_hi = 0
        c_lo = mb >> (-shift) if -shift < 63 else 0
    for k in range(n):
        hi[k], lo[k] = _limbs(ms[k], es[k] - e_min)
    return hi, lo, c_hi, c_lo, True


@nb.njit(cache=True)
def _solve01_kernel(values: np.ndarray, costs: np.ndarray, budget: float) -> tuple[
        np.ndarray, int, int, np.ndarray]:
    """(mask, status, error code/index, stats) for the 0/1 knapsack."""
    n = values.shape[0]
    stats = np.zeros(6)
    mask = np.zeros(n, dtype=np.bool_)
    code, bad = _first_bad(values, costs)
    if code != 0:
        return mask, -code, bad, stats
    n_cand = 0
    v_free = 0.0
    for i in range(n):
        if values[i] > 0.0 and costs[i] <= budget:
            if costs[i] == 0.0:
                mask[i] = True
                v_free += values[i]
            else:
                n_cand += 1
    cand = np.empty(n_cand, dtype=np.int64)
    k = 0
    for i in range(n):
        if values[i] > 0.0 and 0.0 < costs[i] <= budget:
            cand[k] = i
            k += 1
    stats[0] = v_free
    if n_cand == 0:
        return mask, _OK, 0, stats
    hi, lo, c_hi, c_lo, ok = _scale(costs, cand, budget)
    if not ok:
        return mask, _OVERFLOW, 0, stats
    # all-fit shortcut (exact)
    th = 0
    tl = 0
    for k in range(n_cand):
        th, tl = _add(th, tl, hi[k], lo[k])
    if _le(th, tl, c_hi, c_lo):
        for k in range(n_cand):
            mask[cand[k]] = True
        stats[0] = v_free
        for k in range(n_cand):
            stats[0] += values[cand[k]]
        stats[1] = stats[0]
        stats[2] = n_cand
        stats[5] = 1
        return mask, _OK, 0, stats
    # singleton groups {nothing, item}, in order of decreasing efficiency (ties: index)
    eff = np.empty(n_cand)
    for k in range(n_cand):
        eff[k] = -values[cand[k]] / costs[cand[k]]
    order = np.argsort(eff, kind="mergesort")
    g_start = np.empty(n_cand + 1, dtype=np.int64)
    alt_item = np.empty(2 * n_cand, dtype=np.int64)
    alt_hi = np.zeros(2 * n_cand, dtype=np.int64)
    alt_lo = np.zeros(2 * n_cand, dtype=np.int64)
    alt_v = np.zeros(2 * n_cand)
    for g in range(n_cand):
        k = order[g]
        g_start[g] = 2 * g
        alt_item[2 * g] = -1
        alt_item[2 * g + 1] = cand[k]
        alt_hi[2 * g + 1] = hi[k]
        alt_lo[2 * g + 1] = lo[k]
        alt_v[2 * g + 1] = values[cand[k]]
    g_start[n_cand] = 2 * n_cand
    choice = _solve_mckp(g_start, alt_item, alt_hi, alt_lo, alt_v, c_hi, c_lo, v_free, stats)
    for g in range(n_cand):
        it = alt_item[choice[g]]
        if it >= 0:
            mask[it] = True
    return mask, _OK, 0, stats


@nb.njit(cache=True)
def _solve_mc_kernel(values: np.ndarray, costs: np.ndarray, groups: np.ndarray,
                     budget: float) -> tuple[np.ndarray, int, int, np.ndarray]:
    """(mask, status, error code/index, stats) for the multiple-choice knapsack."""
    n = values.shape[0]
    stats = np.zeros(6)
    mask = np.zeros(n, dtype=np.bool_)
    code, bad = _first_bad(values, costs)
    if code != 0:
        return mask, -code, bad, stats
    n_cand = 0
    for i in range(n):
        if values[i] > 0.0 and costs[i] <= budget:
            n_cand += 1
    if n_cand == 0:
        return mask, _OK, 0, stats
    cand = np.empty(n_cand, dtype=np.int64)
    k = 0
    n_pos = 0
    for i in range(n):
        if values[i] > 0.0 and costs[i] <= budget:
            cand[k] = i
            k += 1
            if costs[i] > 0.0:
                n_pos += 1
    pos = np.empty(n_pos, dtype=np.int64)
    k = 0
    for i in range(n_cand):
        if costs[cand[i]] > 0.0:
            pos[k] = cand[i]
            k += 1
    c_hi = 0
    c_lo = 0
    hi_p = np.zeros(0, dtype=np.int64)
    lo_p = np.zeros(0, dtype=np.int64)
    if n_pos > 0:  # then budget > 0
        hi_p, lo_p, c_hi, c_lo, ok = _scale(costs, pos, budget)
        if not ok:
            return mask, _OVERFLOW, 0, stats
    w_hi = np.zeros(n, dtype=np.int64)
    w_lo = np.zeros(n, dtype=np.int64)
    for k in range(n_pos):
        w_hi[pos[k]] = hi_p[k]
        w_lo[pos[k]] = lo_p[k]
    # sort candidates by (group, cost, value desc, index): stable sorts, last key first
    cv = np.empty(n_cand)
    for k in range(n_cand):
        cv[k] = -values[cand[k]]
    o1 = np.argsort(cv, kind="mergesort")
    c1 = cand[o1]
    cc = np.empty(n_cand)
    for k in range(n_cand):
        cc[k] = costs[c1[k]]
    o2 = np.argsort(cc, kind="mergesort")
    c2 = c1[o2]
    gg = groups[c2]
    o3 = np.argsort(gg, kind="mergesort")
    srt = c2[o3]
    # Pareto alternatives per group, "nothing" first
    g_start = np.empty(n_cand + 1, dtype=np.int64)
    alt_item = np.empty(2 * n_cand, dtype=np.int64)
    alt_hi = np.zeros(2 * n_cand, dtype=np.int64)
    alt_lo = np.zeros(2 * n_cand, dtype=np.int64)
    alt_v = np.zeros(2 * n_cand)
    na = 0
    ng = 0
    k = 0
    while k < n_cand:
        gid = groups[srt[k]]
        g_start[ng] = na
        ng += 1
        alt_item[na] = -1
        alt_v[na] = 0.0
        na += 1
        while k < n_cand and groups[srt[k]] == gid:
            it = srt[k]
            last = na - 1
            if values[it] > alt_v[last]:
                if w_hi[it] == alt_hi[last] and w_lo[it] == alt_lo[last]:
                    na -= 1  # same weight, worth more: replaces the last alternative
                alt_item[na] = it
                alt_hi[na] = w_hi[it]
                alt_lo[na] = w_lo[it]
                alt_v[na] = values[it]
                na += 1
            k += 1
    g_start[ng] = na
    stats[2] = n_cand
    choice = _solve_mckp(g_start[: ng + 1], alt_item[:na], alt_hi[:na], alt_lo[:na], alt_v[:na],
                         c_hi, c_lo, 0.0, stats)
    for g in range(ng):
        it = alt_item[choice[g]]
        if it >= 0:
            mask[it] = True
    return mask, _OK, 0, stats


@nb.njit(cache=True)
def _greedy_kernel(values: np.ndarray, costs: np.ndarray, budget: float,
                   best_single: bool) -> tuple[np.ndarray, int, int]:
    """Ratio greedy (skip what does not fit) with the best-single-item fix; exact weights."""
    n = values.shape[0]
    mask = np.zeros(n, dtype=np.bool_)
    code, bad = _first_bad(values, costs)
    if code != 0:
        return mask, -code, bad
    n_pos = 0
    for i in range(n):
        if values[i] > 0.0 and costs[i] <= budget:
            if costs[i] == 0.0:
                mask[i] = True
            else:
                n_pos += 1
    pos = np.empty(n_pos, dtype=np.int64)
    k = 0
    for i in range(n):
        if values[i] > 0.0 and 0.0 < costs[i] <= budget:
            pos[k] = i
            k += 1
    if n_pos == 0:
        return mask, _OK, 0
    hi, lo, c_hi, c_lo, ok = _scale(costs, pos, budget)
    if not ok:
        return mask, _OVERFLOW, 0
    eff = np.empty(n_pos)
    for k in range(n_pos):
        eff[k] = -values[pos[k]] / costs[pos[k]]
    order = np.argsort(eff, kind="mergesort")
    uh = 0
    ul = 0
    gv = 0.0
    taken = np.zeros(n_pos, dtype=np.bool_)
    for r in range(n_pos):
        k = order[r]
        nh, nl = _add(uh, ul, hi[k], lo[k])
        if _le(nh, nl, c_hi, c_lo):
            uh, ul = nh, nl
            taken[k] = True
            gv += values[pos[k]]
    single = -1
    if best_single:
        for k in range(n_pos):
            if single < 0 or values[pos[k]] > values[pos[single]]:
                single = k
    if single >= 0 and values[pos[single]] > gv:
        mask[pos[single]] = True
    else:
        for k in range(n_pos):
            if taken[k]:
                mask[pos[k]] = True
    return mask, _OK, 0


# ---------------------------------------------------------------------------
# exact pure-Python fallback (costs spanning > ~2**60 in ratio)
# ---------------------------------------------------------------------------


def _solve_mc_exact_py(values: np.ndarray, costs: np.ndarray, groups: np.ndarray,
                       budget: float) -> np.ndarray:
    """Exact MCKP by Nemhauser-Ullmann Pareto lists over Python integers (slow path).

    Weights are ``Fraction(cost)`` scaled to integers by the common power-of-two denominator.
    States ``(w, p)`` with ``w > budget`` are dropped, dominated states removed, and a state is
    fathomed if ``p`` plus the best value of every remaining group cannot beat the incumbent.
    """
    n = values.shape[0]
    mask = np.zeros(n, dtype=bool)
    idx = [i for i in range(n) if values[i] > 0 and costs[i] <= budget]
    if not idx:
        return mask
    fr = {i: Fraction(float(costs[i])) for i in idx}
    den = max([f.denominator for f in fr.values()] + [Fraction(budget).denominator])
    w = {i: int(fr[i] * den) for i in idx}
    cap = math.floor(Fraction(budget) * den)
    by_group: dict[int, list[int]] = {}
    for i in idx:
        by_group.setdefault(int(groups[i]), []).append(i)
    gids = sorted(by_group)
    alts = []
    for gid in gids:
        items = sorted(by_group[gid], key=lambda i: (w[i], -values[i], i))
        pareto: list[int] = []
        lastv = 0.0
        for i in items:
            if values[i] > lastv:
                pareto.append(i)
                lastv = float(values[i])
        alts.append(pareto)
    # groups with a free choice first: they are never fathomed before they are taken
    alts.sort(key=lambda a: w[a[0]] != 0)
    rest = [0.0] * (len(alts) + 1)
    for k in range(len(alts) - 1, -1, -1):
        rest[k] = rest[k + 1] + max(float(values[i]) for i in alts[k])
    # state: (weight, value, chosen items as a linked tuple); "nothing" is always allowed
    states: list[tuple[int, float, tuple]] = [(0, 0.0, ())]
    z, z_sel = 0.0, ()
    for k, group_alts in enumerate(alts):
        # a free item of positive value replaces "nothing" (as in the kernel; no reliance on
        # float sums, which can absorb a tiny value)
        cand = [] if w[group_alts[0]] == 0 else list(states)
        for wt, p, sel in states:
            for i in group_alts:
                nw = wt + w[i]
                if nw <= cap:
                    cand.append((nw, p + float(values[i]), (i, sel)))
        cand.sort(key=lambda s: (s[0], -s[1]))
        states = []
        last = -math.inf
        for s in cand:
            if s[1] > last:  # not dominated (a fathomed dominator fathoms it too)
                last = s[1]
                if s[1] + rest[k + 1] > z:
                    states.append(s)
        for s in states:
            if s[1] > z:
                z, z_sel = s[1], s[2]
    sel = z_sel
    while sel:
        mask[sel[0]] = True
        sel = sel[1]
    return mask


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------


def _arrays(values: Any, costs: Any) -> tuple[np.ndarray, np.ndarray]:
    v = np.ascontiguousarray(values, dtype=np.float64)
    c = np.ascontiguousarray(costs, dtype=np.float64)
    if v.ndim != 1:
        raise ValueError(f"values must be a 1-D array, got shape {v.shape}")
    if c.shape != v.shape:
        raise ValueError(f"costs must have the same shape as values {v.shape}, got shape {c.shape}")
    return v, c


def _budget(budget: Any) -> float:
    try:
        b = float(budget)
    except (TypeError, ValueError):
        raise ValueError(f"budget must be a finite number >= 0, got {budget!r}") from None
    if not math.isfinite(b) or b < 0:
        raise ValueError(f"budget must be a finite number >= 0, got {budget!r}")
    return b


def _raise_bad(status: int, bad: int, v: np.ndarray, c: np.ndarray) -> None:
    if status == -1:
        raise ValueError(f"values must be finite, got values[{bad}] = {v[bad]}")
    if status == -2:
        raise ValueError(f"costs must be finite, got costs[{bad}] = {c[bad]}")
    raise ValueError(f"costs must be >= 0, got costs[{bad}] = {c[bad]}")


def _check_units(units: Any) -> None:
    if units is None:
        return
    if isinstance(units, bool) or not isinstance(units, Integral) or units < 1:
        raise ValueError(f"units must be an integer >= 1, got {units!r}")
    warnings.warn("knapsack.solve(units=...) is ignored: the solver is exact for real costs",
                  DeprecationWarning, stacklevel=3)


def _solution_info(v: np.ndarray, c: np.ndarray, sel: np.ndarray, stats: np.ndarray,
                   method: str | None = None) -> dict[str, Any]:
    value = float(v[sel].sum())
    return {
        "value": value,
        "cost": math.fsum(c[sel].tolist()),
        "lp_bound": float(stats[_ST_LP]) if stats[_ST_METHOD] >= 1 else value,
        "n_items": int(stats[_ST_ITEMS]),
        "n_core": int(stats[_ST_CORE]),
        "n_states": int(stats[_ST_STATES]),
        "method": method or _METHODS[int(stats[_ST_METHOD])],
    }


# ---------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------


@overload
def solve(values: np.ndarray, costs: np.ndarray, budget: float, *, units: int | None = ...,
          return_info: Literal[False] = ...) -> np.ndarray: ...
@overload
def solve(values: np.ndarray, costs: np.ndarray, budget: float, *, units: int | None = ...,
          return_info: Literal[True]) -> tuple[np.ndarray, dict[str, Any]]: ...
def solve(
    values: np.ndarray,
    costs: np.ndarray,
    budget: float,
    *,
    units: int | None = None,
    return_info: bool = False,
) -> np.ndarray | tuple[np.ndarray, dict[str, Any]]:
    """Choose items maximising ``sum(values[sel])`` with ``sum(costs[sel]) <= budget``, exactly.

    Parameters
    ----------
    values, costs:
        1-D arrays of equal length: utility (any finite float) and bandwidth (finite,
        ``>= 0``, any real value: no grid) of each candidate.
    budget:
        Finite, ``>= 0``. With ``budget == 0`` only zero-cost items of positive value are taken.
    units:
        Ignored (a cost grid; the solver is exact for real costs); validated, warns if given.
    return_info:
        Also return a dict: ``value`` (selected utility), ``cost`` (``math.fsum`` of the
        selected costs, ``<= budget``), ``lp_bound`` (Dantzig bound, ``>= value``),
        ``n_items`` (items after the exact reduction), ``n_core`` (core layers the DP ran),
        ``n_states`` (DP states created), ``method`` (``"empty"``, ``"all_fit"``, ``"greedy"``
        -- the greedy solution was proved optimal --, ``"core"`` or ``"exact_fallback"``).

    Returns
    -------
    A boolean mask of an optimal selection (see the module docstring for the method, the
    exactness guarantee and the tie-breaking rule).
    """
    v, c = _arrays(values, costs)
    b = _budget(budget)
    _check_units(units)
    sel, status, bad, stats = _solve01_kernel(v, c, b)
    method = None
    if status < 0:
        _raise_bad(status, bad, v, c)
    if status == _OVERFLOW:
        sel = _solve_mc_exact_py(v, c, np.arange(v.size), b)
        method = "exact_fallback"
    if not return_info:
        return sel
    return sel, _solution_info(v, c, sel, stats, method)


@overload
def solve_mc(values: np.ndarray, costs: np.ndarray, groups: np.ndarray, budget: float, *,
             return_info: Literal[False] = ...) -> np.ndarray: ...
@overload
def solve_mc(values: np.ndarray, costs: np.ndarray, groups: np.ndarray, budget: float, *,
             return_info: Literal[True]) -> tuple[np.ndarray, dict[str, Any]]: ...
def solve_mc(
    values: np.ndarray,
    costs: np.ndarray,
    groups: np.ndarray,
    budget: float,
    *,
    return_info: bool = False,
) -> np.ndarray | tuple[np.ndarray, dict[str, Any]]:
    """Exact multiple-choice knapsack: at most one item per group, total cost ``<= budget``.

    Maximises ``sum(values[sel])`` subject to ``sum(costs[sel]) <= budget`` and, for every
    group id ``g``, at most one selected ``i`` with ``groups[i] == g``. ``groups`` is an
    integer array of the same length as ``values`` (any ids, need not be contiguous).
    Items with ``value <= 0`` or ``cost > budget`` are never selected; a group may stay empty.
    Exact for real costs, deterministic (module docstring); ``return_info`` as in
    :func:`solve`.
    """
    v, c = _arrays(values, costs)
    g = np.asarray(groups)
    if g.shape != v.shape:
        raise ValueError(f"groups must have the same shape as values {v.shape}, got shape "
                         f"{g.shape}")
    if g.size and not np.issubdtype(g.dtype, np.integer):
        if not (np.issubdtype(g.dtype, np.floating) and np.all(np.isfinite(g))
                and np.all(g == np.round(g))):
            raise ValueError(f"groups must be integer ids, got dtype {g.dtype}")
    g = np.ascontiguousarray(g, dtype=np.int64)
    b = _budget(budget)
    sel, status, bad, stats = _solve_mc_kernel(v, c, g, b)
    method = None
    if status < 0:
        _raise_bad(status, bad, v, c)
    if status == _OVERFLOW:
        sel = _solve_mc_exact_py(v, c, g, b)
        method = "exact_fallback"
    if not return_info:
        return sel
    return sel, _solution_info(v, c, sel, stats, method)


def greedy(values: np.ndarray, costs: np.ndarray, budget: float, *,
           best_single: bool = True) -> np.ndarray:
    """Ratio greedy: by decreasing ``value / cost`` (ties: lower index), take what still fits.

    Zero-cost items of positive value are always taken, ``value <= 0`` never. With
    ``best_single`` (default) the single most valuable item that fits alone replaces the greedy
    selection when it is worth strictly more: the classic 1/2-approximation (e.g. Kellerer,
    Pferschy & Pisinger 2004, Sec. 2.5). Feasibility is exact as in :func:`solve`.
    """
    v, c = _arrays(values, costs)
    b = _budget(budget)
    sel, status, bad = _greedy_kernel(v, c, b, bool(best_single))
    if status < 0:
        _raise_bad(status, bad, v, c)
    if status == _OVERFLOW:  # exact rational bookkeeping
        sel = np.zeros(v.size, dtype=bool)
        sel[(v > 0) & (c == 0)] = True
        pos = np.flatnonzero((v > 0) & (c > 0) & (c <= b))
        with np.errstate(over="ignore"):
            order = pos[np.lexsort((pos, -(v[pos] / c[pos])))]
        left = Fraction(b)
        gv = 0.0
        taken = np.zeros(v.size, dtype=bool)
        for i in order.tolist():
            ci = Fraction(float(c[i]))
            if ci <= left:
                left -= ci
                taken[i] = True
                gv += float(v[i])
        single = int(pos[np.argmax(v[pos])]) if (best_single and pos.size) else -1
        if single >= 0 and v[single] > gv:
            sel[single] = True
        else:
            sel |= taken
    return sel


def fractional_upper_bound(values: np.ndarray, costs: np.ndarray, budget: float) -> float:
    """Optimum of the LP relaxation (Dantzig bound) of the 0/1 problem.

    An upper bound on the value of any selection with ``sum(costs) <= budget``.
    """
    v, c = _arrays(values, costs)
    b = _budget(budget)
    keep = (v > 0) & (c <= b)
    free = keep & (c <= 0)
    total = float(v[free].sum())
    rest = keep & ~free
    v, c = v[rest], c[rest]
    density = v / c
    order = np.lexsort((c, -density))  # by density, descending
    cum = np.cumsum(c[order])
    k = int(np.searchsorted(cum, b, side="right"))
    total += float(v[order[:k]].sum())
    if k < order.size:
        spent = float(cum[k - 1]) if k > 0 else 0.0
        total += float(v[order[k]]) * (b - spent) / float(c[order[k]])
    return total


def round_costs(
    costs: np.ndarray, budget: float, units: int = DEFAULT_UNITS
) -> tuple[np.ndarray, float]:
    """Integer weights and resolution of a gridded instance (not used by :func:`solve`).

    Returns ``(weights, resolution)`` with ``units * resolution <= budget`` (exactly) and
    ``weights[i]`` the smallest integer ``>= 1`` with ``weights[i] * resolution >= costs[i]``
    (``0`` for zero costs), capped at ``units`` for costs ``<= budget``; costs above the budget
    get ``units + 1``. For benchmarks that feed OR-Tools' DP solver a gridded instance.
    Requires ``budget > 0``.
    """
    _, c = _arrays(np.zeros(np.shape(costs)), costs)
    b = _budget(budget)
    if isinstance(units, bool) or not isinstance(units, Integral) or units < 1:
        raise ValueError(f"units must be an integer >= 1, got {units!r}")
    if b <= 0:
        raise ValueError(f"budget must be > 0 to round costs, got {budget!r}")
    if np.any(~np.isfinite(c)) or np.any(c < 0):
        raise ValueError("costs must be finite and >= 0")
    r = Fraction(b) / units
    res = float(r)
    while Fraction(units) * Fraction(res) > Fraction(b):
        res = math.nextafter(res, 0.0)
    fres = Fraction(res)
    weights = np.zeros(c.size, dtype=np.int64)
    for i, ci in enumerate(c.tolist()):
        if ci <= 0:
            continue
        if ci > b:
            weights[i] = units + 1
            continue
        w = math.ceil(Fraction(ci) / fres)
        weights[i] = min(max(w, 1), units)
    return weights, res


def best_per_group(values: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """bool mask: in every group the item of largest value among those with value > 0 (ties: the
    lowest index) -- the multiple-choice optimum when the budget is unlimited."""
    v = np.asarray(values, dtype=np.float64)
    g = np.asarray(groups)
    chosen = np.zeros(v.size, dtype=bool)
    pos = np.flatnonzero(v > 0)
    if pos.size:
        order = pos[np.lexsort((pos, -v[pos], g[pos]))]
        first = np.ones(order.size, dtype=bool)
        first[1:] = g[order[1:]] != g[order[:-1]]
        chosen[order[first]] = True
    return chosen
