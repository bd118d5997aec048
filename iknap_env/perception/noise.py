"""Sensor noise models by name: the position-noise standard deviation σ [m] of a reading as a
function of the robot-worker distance d [m] (the config's ``sensors.noise_model``).

A model is defined once, as a scalar function ``sigma(d, c0, c1, c2, c3) -> float`` compiled
to a numba ``cfunc`` of :data:`SIGNATURE`. The perception kernel calls it for every visible
pair through its address (:func:`call_sigma`: the kernel's arguments stay plain numbers, so
its numba cache holds for every model), and :func:`iknap_env.perception.sensors.noise_sigma`
applies the same compiled function to arrays. ``c0 ...`` are the values of the
``SensorConfig`` fields the model names (``params``, in that order; at most
:data:`MAX_COEFS`, the rest 0). The fields named in ``positive`` must be > 0 (the config
checks it): a reading needs σ > 0 at every distance.

Built in: ``quadratic`` (the default, σ = σ0 + α·d²: accuracy falls with distance) and
``paper`` (the paper's literal α / d², d clamped below at ``paper_d_min``; it makes far workers
the *better* seen, the opposite of what the paper says in words). A new model is one
decorated function in any module imported before a config that names it is validated::

    @register_noise_model("linear", params=("sigma0", "noise_alpha"))
    def linear(d, sigma0, alpha, _c2, _c3):
        return sigma0 + alpha * d

(compiled at registration, in every process; a function given already compiled, as
``numba.cfunc(SIGNATURE, cache=True)``, is taken as it is and compiles once). This module
imports nothing of the env: the config validates ``sensors.noise_model`` against
:func:`names` and the ``positive`` fields of :func:`get`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import numba
from llvmlite import ir  # type: ignore[import-untyped]
from numba import types
from numba.core.ccallback import CFunc
from numba.extending import intrinsic

__all__ = ["MAX_COEFS", "SIGNATURE", "NoiseModel", "register_noise_model", "get", "names",
           "unregister", "call_sigma"]

#: How many coefficients a model may read (it always gets this many; unused ones are 0).
MAX_COEFS = 4
#: The signature of every model's compiled function: ``sigma(d, c0, c1, c2, c3) -> float64``.
SIGNATURE = types.float64(*[types.float64] * (1 + MAX_COEFS))


@dataclass(frozen=True)
class NoiseModel:
    """One registered noise model.

    Attributes
    ----------
    name: the value of ``sensors.noise_model`` that selects it.
    sigma: the compiled ``sigma(d, c0, c1, c2, c3)`` (a numba ``cfunc`` of :data:`SIGNATURE`).
    address: its machine-code address, what the kernels call (:func:`call_sigma`).
    params: the ``SensorConfig`` fields passed as ``coef[0], coef[1], ...``.
    positive: the fields among them that must be > 0 for σ to be > 0 at every distance.
    doc: one line: the formula and what it models.
    """

    name: str
    sigma: CFunc
    address: int
    params: tuple[str, ...]
    positive: tuple[str, ...] = ()
    doc: str = ""

    def coef(self, sensors: Any) -> tuple[float, float, float, float]:
        """The coefficients from a ``SensorConfig`` (its fields ``params``), padded with 0."""
        values = [float(getattr(sensors, p)) for p in self.params]
        return (*values, *[0.0] * (MAX_COEFS - len(values)))  # type: ignore[return-value]


_MODELS: dict[str, NoiseModel] = {}


def register_noise_model(name: str, params: tuple[str, ...], positive: tuple[str, ...] = (),
                         doc: str = "", *, replace: bool = False
                         ) -> Callable[[Callable[..., float]], NoiseModel]:
    """Decorator: register ``sigma(d, c0, c1, c2, c3)`` as the noise model ``name`` and return its
    :class:`NoiseModel`. The function is compiled as a numba ``cfunc`` of :data:`SIGNATURE`
    (or given compiled already, as one). ValueError for a name already registered (unless
    ``replace``), more than :data:`MAX_COEFS` params, a ``positive`` field not in ``params``,
    or a compiled function of another signature."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"noise model name must be a non-empty string, got {name!r}")
    if name in _MODELS and not replace:
        raise ValueError(f"noise model {name!r} is already registered; allowed: a new name "
                         f"(registered: {names()}) or replace=True")
    params = tuple(params)
    if len(params) > MAX_COEFS or not all(isinstance(p, str) for p in params):
        raise ValueError(f"noise model {name!r}: params = {params!r}; allowed: at most "
                         f"{MAX_COEFS} SensorConfig field names")
    extra = set(positive) - set(params)
    if extra:
        raise ValueError(f"noise model {name!r}: positive = {tuple(positive)!r} names "
                         f"{sorted(extra)}, not in params {params!r}")

    def register(fn: Callable[..., float]) -> NoiseModel:
        if isinstance(fn, CFunc):
            sig = getattr(fn, "_sig", None)
            if sig != SIGNATURE:
                raise ValueError(f"noise model {name!r}: compiled with {sig}; allowed: "
                                 f"{SIGNATURE}")
            compiled = fn
        else:
            compiled = numba.cfunc(SIGNATURE)(getattr(fn, "py_func", fn))  # no cache: any module
        model = NoiseModel(name, compiled, int(compiled.address or 0), params, tuple(positive),
                           doc)
        _MODELS[name] = model
        return model

    return register


def get(name: str) -> NoiseModel:
    """The model ``name``; ValueError naming the value and the registered names otherwise."""
    try:
        return _MODELS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown noise model {name!r}; allowed: {names()}") from None


def names() -> tuple[str, ...]:
    """The registered models, built-in first, then in registration order."""
    return tuple(_MODELS)


def unregister(name: str) -> None:
    """Remove the model ``name`` if registered (a test that registers one cleans up)."""
    _MODELS.pop(name, None)


@intrinsic
def _call_sigma(typingctx: Any, address: Any, d: Any, coef: Any) -> Any:
    if not (isinstance(coef, types.UniTuple) and coef.count == MAX_COEFS
            and coef.dtype == types.float64):
        return None
    sig = types.float64(types.intp, types.float64, coef)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        dbl = ir.DoubleType()
        fn = builder.inttoptr(args[0], ir.FunctionType(dbl, [dbl] * (1 + MAX_COEFS))
                              .as_pointer())
        coefs = [builder.extract_value(args[2], k) for k in range(MAX_COEFS)]
        return builder.call(fn, [args[1], *coefs])

    return sig, codegen


#: In a numba kernel: ``call_sigma(address, d, coef)``, the noise model at ``address``
#: (``NoiseModel.address``) at distance ``d`` with the coefficients ``coef`` (a tuple of
#: :data:`MAX_COEFS` floats).
call_sigma = cast(Callable[[int, float, tuple[float, float, float, float]], float], _call_sigma)


@numba.cfunc(SIGNATURE, cache=True)
def _quadratic(d: float, sigma0: float, alpha: float, _c2: float, _c3: float) -> float:
    return sigma0 + alpha * d * d


@numba.cfunc(SIGNATURE, cache=True)
def _paper(d: float, alpha: float, d_min: float, _c2: float, _c3: float) -> float:
    dc = max(d, d_min)  # the clamp keeps α / d² finite at the robot
    return alpha / (dc * dc)


register_noise_model("quadratic", ("sigma0", "noise_alpha"),
                     doc="σ0 + α·d²: accuracy falls with distance (default)")(_quadratic)
register_noise_model("paper", ("noise_alpha", "paper_d_min"), positive=("noise_alpha",),
                     doc="α / max(d, d_min)²: the paper's literal formula (far workers seen "
                         "better; σ0 unused)")(_paper)
