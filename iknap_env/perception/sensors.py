"""Line-of-sight occlusion and noisy perception of human workers.

Units: positions in metres [m], velocities in [m/s], noise standard deviations
in [m] (position) and [m/s] (velocity).

Static obstacles (warehouse shelves) are axis-aligned boxes given as a
``float64[K, 4]`` array of ``(xmin, ymin, xmax, ymax)`` rows.

Occlusion convention
--------------------
A segment ``p0 -> p1`` is **blocked** iff the *open* segment
``{p0 + t (p1 - p0) : 0 < t < 1}`` intersects the *closed* box (interior or
boundary) of at least one obstacle. Consequences:

* grazing a box edge or corner counts as blocked;
* an endpoint lying exactly on a box boundary, with the rest of the segment
  outside, does not block by itself (a robot touching a shelf can still see);
* an endpoint strictly inside a box blocks (the open segment enters the box);
* a zero-length segment is blocked iff its point lies in a closed box.

For generic positions (no exact tangencies, endpoints outside boxes) this is
the same answer as pymunk's ``Space.segment_query_first(p0, p1, 0, ...)``
against static box polygons (checked in the tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from iknap_env.config import EnvConfig
from iknap_env.perception import noise as noise_models

__all__ = [
    "draw_noise",
    "ObserveParams",
    "Observation",
    "SensorParams",
    "mutual_occlusion",
    "noise_sigma",
    "observe",
    "segment_blocked",
    "visibility",
    "visible_points",
]

def _as_boxes(boxes: np.ndarray | None) -> np.ndarray:
    """Return ``boxes`` as a C-contiguous ``float64[K, 4]`` array (K may be 0)."""
    if boxes is None:
        return np.zeros((0, 4), dtype=np.float64)
    b = np.ascontiguousarray(boxes, dtype=np.float64)
    if b.size == 0:
        return np.zeros((0, 4), dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 4:
        raise ValueError(f"boxes must have shape (K, 4), got {b.shape}")
    return b


def _as_points(points: np.ndarray, name: str) -> np.ndarray:
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.size == 0:
        return np.zeros((0, 2), dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), got {p.shape}")
    return p


# ---------------------------------------------------------------------------
# numba kernels
# ---------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def _segment_hits_box(
    p0x: float, p0y: float, dx: float, dy: float,
    xmin: float, ymin: float, xmax: float, ymax: float,
) -> bool:
    """Slab test: does the open segment p0 + t*(dx, dy), t in (0, 1), meet the closed box?"""
    t_lo = -np.inf
    t_hi = np.inf
    # x slab
    if dx == 0.0:
        if p0x < xmin or p0x > xmax:
            return False
    else:
        inv = 1.0 / dx
        ta = (xmin - p0x) * inv
        tb = (xmax - p0x) * inv
        if ta > tb:
            ta, tb = tb, ta
        t_lo = ta
        t_hi = tb
    # y slab
    if dy == 0.0:
        if p0y < ymin or p0y > ymax:
            return False
    else:
        inv = 1.0 / dy
        ta = (ymin - p0y) * inv
        tb = (ymax - p0y) * inv
        if ta > tb:
            ta, tb = tb, ta
        if ta > t_lo:
            t_lo = ta
        if tb < t_hi:
            t_hi = tb
    # closed interval [t_lo, t_hi] of the line inside the box must meet (0, 1)
    return t_lo <= t_hi and t_hi > 0.0 and t_lo < 1.0


@nb.njit(cache=True)
def segment_blocked(p0x: float, p0y: float, p1x: float, p1y: float, boxes: np.ndarray) -> bool:
    """True iff the open segment p0->p1 meets any closed box (see module docstring).

    Boxes clear of the segment's bounding box (grown by 1e-9 m, far above the rounding of
    its end points) cannot be met and are skipped before the slab test: the same answer
    (``tests/perception/test_sensors.py`` compares with the plain test), most of the map's
    boxes skipped for a sensor ray or a blind-corner probe."""
    dx = p1x - p0x
    dy = p1y - p0y
    x_lo, x_hi = min(p0x, p1x) - 1e-9, max(p0x, p1x) + 1e-9
    y_lo, y_hi = min(p0y, p1y) - 1e-9, max(p0y, p1y) + 1e-9
    for k in range(boxes.shape[0]):
        # one branch on the four tests (``|``, not ``or``: each test alone is a coin flip)
        if ((boxes[k, 0] > x_hi) | (boxes[k, 2] < x_lo)
                | (boxes[k, 1] > y_hi) | (boxes[k, 3] < y_lo)):
            continue
        if _segment_hits_box(p0x, p0y, dx, dy, boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3]):
            return True
    return False


@nb.njit(cache=True)
def _visibility_kernel(
    observers: np.ndarray, targets: np.ndarray, boxes: np.ndarray, max_range: float
) -> np.ndarray:
    n = observers.shape[0]
    m = targets.shape[0]
    out = np.zeros((n, m), dtype=np.bool_)
    r2 = max_range * max_range
    for i in range(n):
        ox = observers[i, 0]
        oy = observers[i, 1]
        for j in range(m):
            tx = targets[j, 0]
            ty = targets[j, 1]
            dx = tx - ox
            dy = ty - oy
            if dx * dx + dy * dy > r2:
                continue
            out[i, j] = not segment_blocked(ox, oy, tx, ty, boxes)
    return out


@nb.njit(cache=True)
def mutual_occlusion_kernel(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """:func:`mutual_occlusion` on float64 [n, 2] points and [K, 4] boxes (no checks)."""
    n = points.shape[0]
    out = np.zeros((n, n), dtype=np.bool_)
    for i in range(n):
        for j in range(i + 1, n):
            b = segment_blocked(points[i, 0], points[i, 1], points[j, 0], points[j, 1], boxes)
            out[i, j] = b
            out[j, i] = b
    return out


# ---------------------------------------------------------------------------
# Python wrappers
# ---------------------------------------------------------------------------


def visibility(
    observers: np.ndarray,
    targets: np.ndarray,
    boxes: np.ndarray,
    max_range: float = np.inf,
) -> np.ndarray:
    """Line-of-sight matrix ``bool[n, m]``.

    ``out[i, j]`` is True iff the segment ``observers[i] -> targets[j]`` is not
    blocked by any box and its length is ``<= max_range`` [m].
    """
    o = _as_points(observers, "observers")
    t = _as_points(targets, "targets")
    return _visibility_kernel(o, t, _as_boxes(boxes), float(max_range))


def mutual_occlusion(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Pairwise occlusion ``bool[n, n]``: True where the line of sight i<->j is blocked.

    Symmetric by construction (each unordered pair is tested once) and False on
    the diagonal. Used as the robot-robot communication-cost indicator I_occl.
    """
    p = _as_points(points, "points")
    return mutual_occlusion_kernel(p, _as_boxes(boxes))


def visible_points(
    origin: np.ndarray, points: np.ndarray, boxes: np.ndarray, max_range: float = np.inf
) -> np.ndarray:
    """``bool[k]``: True where ``points[k]`` is visible from ``origin`` (shape (2,))."""
    o = np.asarray(origin, dtype=np.float64).reshape(1, 2)
    return visibility(o, points, boxes, max_range)[0]


def noise_sigma(d: np.ndarray, model: str = "quadratic",
                coef: tuple[float, ...] = (0.02, 0.02)) -> np.ndarray:
    """Position-noise standard deviation [m] at distances ``d`` [m]: the registered noise
    model ``model``'s compiled function (:mod:`iknap_env.perception.noise`, the one the
    perception kernel calls) applied to every element. ``coef``: the model's parameters in
    the order of its ``params`` (``quadratic``: sigma0, alpha; ``paper``: alpha, d_min).

    Raises
    ------
    ValueError
        For an unknown ``model`` (naming the value and the registered ones) or more
        coefficients than the model reads.
    """
    m = noise_models.get(model)
    if len(coef) > len(m.params):
        raise ValueError(f"noise model {model!r} reads {len(m.params)} coefficients "
                         f"{m.params}, got {len(coef)}: {tuple(coef)!r}")
    d_arr = np.asarray(d, dtype=np.float64)
    padded = (*map(float, coef), *[0.0] * (noise_models.MAX_COEFS - len(coef)))
    return _sigma_array(d_arr.ravel(), m.address,
                        padded).reshape(d_arr.shape)  # type: ignore[arg-type]  # 4 by padding


@nb.njit(cache=True)
def _sigma_array(d: np.ndarray, sigma: int, coef: tuple[float, float, float, float]
                 ) -> np.ndarray:
    out = np.empty_like(d)
    for k in range(d.shape[0]):
        out[k] = noise_models.call_sigma(sigma, d[k], coef)
    return out


class ObserveParams(NamedTuple):
    """What the observation kernel takes (:meth:`SensorParams.kernel_args`)."""

    max_range: float  # [m]
    vel_ratio: float  # sigma_vel / sigma_pos [1/s]
    perceived: float  # the robot's sigma / the true sigma
    sigma: int  # the address of the noise model's compiled sigma (``NoiseModel.address``)
    coef: tuple[float, float, float, float]  # its coefficients, padded with 0


@dataclass(frozen=True)
class SensorParams:
    """Perception parameters.

    Attributes
    ----------
    model:
        The registered noise model (:mod:`iknap_env.perception.noise`; the config's
        ``sensors.noise_model``).
    coef:
        Its coefficients: the ``SensorConfig`` fields it names, in its order, padded with 0.
    vel_sigma_ratio:
        Velocity noise ``sigma_vel = ratio * sigma_pos`` [(m/s)/m].
    perceived_factor:
        The robot's self-assigned sigma is ``factor * true sigma`` (the paper's
        sigma* vs sigma): values < 1 model an over-confident perception stack.
    max_range:
        Sensing range [m]; targets farther away are not visible.

    No defaults and no range checks: :meth:`from_config` is the one mapping from a
    ``SensorConfig``, which validates every field (``SensorConfig.validate``); the model
    name is looked up in the registry here too, so a bad one fails at construction.
    """

    model: str
    coef: tuple[float, float, float, float]
    vel_sigma_ratio: float
    perceived_factor: float
    max_range: float

    @classmethod
    def from_config(cls, cfg: EnvConfig) -> SensorParams:
        s = cfg.sensors
        return cls(model=s.noise_model, coef=noise_models.get(s.noise_model).coef(s),
                   vel_sigma_ratio=s.vel_sigma_ratio, perceived_factor=s.perceived_factor,
                   max_range=s.max_range)

    def __post_init__(self) -> None:
        noise_models.get(self.model)  # ValueError naming the registered models
        if len(self.coef) != noise_models.MAX_COEFS:
            raise ValueError(f"coef must hold {noise_models.MAX_COEFS} numbers, got "
                             f"{self.coef!r}")

    def kernel_args(self) -> tuple:
        """``tuple()`` of the observation kernel's :class:`ObserveParams` (the model's compiled
        function by address): a kernel called from Python takes a plain tuple in C, a
        NamedTuple only through its field names (about 1 us a call)."""
        return tuple(ObserveParams(float(self.max_range), float(self.vel_sigma_ratio),
                                   float(self.perceived_factor),
                                   noise_models.get(self.model).address,
                                   tuple(float(c) for c in self.coef)))  # type: ignore[arg-type]


@dataclass
class Observation:
    """Result of :func:`observe` for n robots and m humans.

    Attributes
    ----------
    visible: ``bool[n, m]`` line of sight and within range.
    mean: ``float64[n, m, 4]`` noisy ``(px, py, vx, vy)`` [m, m/s]; 0 where not visible.
    sigma: ``float64[n, m, 2]`` *perceived* ``(sigma_pos, sigma_vel)`` the robot
        attaches to the measurement; 0 where not visible.
    true_sigma: ``float64[n, m, 2]`` the sigma actually used to draw the noise;
        0 where not visible.
    """

    visible: np.ndarray
    mean: np.ndarray
    sigma: np.ndarray
    true_sigma: np.ndarray


@nb.njit(cache=True)
def _observe_kernel(rp: np.ndarray, hp: np.ndarray, hv: np.ndarray, boxes: np.ndarray,
                    noise: np.ndarray, p: ObserveParams
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Visibility and noisy observations in one pass (the noise model's ``p.sigma``)."""
    n, m = rp.shape[0], hp.shape[0]
    vis = _visibility_kernel(rp, hp, boxes, p.max_range)
    mean = np.zeros((n, m, 4))
    sigma = np.zeros((n, m, 2))
    true_sigma = np.zeros((n, m, 2))
    for i in range(n):
        for j in range(m):
            if not vis[i, j]:
                continue
            dx = hp[j, 0] - rp[i, 0]
            dy = hp[j, 1] - rp[i, 1]
            sp = noise_models.call_sigma(p.sigma, math.sqrt(dx * dx + dy * dy), p.coef)
            sv = p.vel_ratio * sp
            true_sigma[i, j, 0] = sp
            true_sigma[i, j, 1] = sv
            mean[i, j, 0] = hp[j, 0] + sp * noise[i, j, 0]
            mean[i, j, 1] = hp[j, 1] + sp * noise[i, j, 1]
            mean[i, j, 2] = hv[j, 0] + sv * noise[i, j, 2]
            mean[i, j, 3] = hv[j, 1] + sv * noise[i, j, 3]
            sigma[i, j, 0] = p.perceived * sp
            sigma[i, j, 1] = p.perceived * sv
    return vis, mean, sigma, true_sigma


def observe(
    robot_pos: np.ndarray,
    human_pos: np.ndarray,
    human_vel: np.ndarray,
    boxes: np.ndarray,
    params: SensorParams,
    rng: np.random.Generator,
) -> Observation:
    """Noisy observations of every human by every robot.

    Noise is drawn with the *true* sigma (the noise model's sigma of the robot-human
    distance); the reported ``sigma`` is ``params.perceived_factor`` times it.
    Exactly ``n * m * 4`` standard normals are drawn from ``rng`` on every call
    (in one ``rng.standard_normal((n, m, 4))``), whatever is visible, so the
    random stream does not depend on the scene geometry.
    """
    rp = _as_points(robot_pos, "robot_pos")
    hp = _as_points(human_pos, "human_pos")
    hv = _as_points(human_vel, "human_vel")
    if hv.shape != hp.shape:
        raise ValueError(f"human_vel shape {hv.shape} != human_pos shape {hp.shape}")
    n, m = rp.shape[0], hp.shape[0]

    vis, mean, sigma, true_sigma = _observe_kernel(rp, hp, hv, _as_boxes(boxes),
                                                   draw_noise(rng, n, m),
                                                   ObserveParams(*params.kernel_args()))
    return Observation(visible=vis, mean=mean, sigma=sigma, true_sigma=true_sigma)


def draw_noise(rng: np.random.Generator, n: int, m: int,
               out: np.ndarray | None = None) -> np.ndarray:
    """The standard normals of one reading: exactly ``n * m * 4``, in one
    ``rng.standard_normal((n, m, 4))``, whatever is visible (the random stream does not
    depend on the scene). ``out`` (float64 [n, m, 4], C order): filled in place and returned,
    the same numbers without a new array (the simulation reuses one per episode)."""
    if out is None:
        return rng.standard_normal((n, m, 4))
    if out.shape != (n, m, 4) or out.dtype != np.float64 or not out.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous float64 array of shape {(n, m, 4)}, got "
                         f"{out.dtype} {out.shape}")
    return rng.standard_normal(out=out)
