# cython: annotation_typing=True
# (compiled, aerial_ftc/core/native.py, every hint in this file is a C type or an exact type
# check: the scalar backend's float functions take and give C doubles, the same values, but an
# int or a bool argument comes back a float; hints that must not check are Any, Value, Vector)
"""The two number types the core computes with: one run of Python floats, or a batch of arrays.

All math in the core (plant, mixer, observers, controllers) is written once, component by
component as the paper writes its equations, against a backend ``xp``:

* :data:`SCALAR` -- a single run. Components are Python floats and a vector is a list of
  floats. Plain float arithmetic is some 20x faster than numpy on one-element arrays, which
  is what lets one run go at tens of thousands of steps per second.
* :data:`ARRAY` -- a batch of N runs. Components are ``(N,)`` arrays and a vector is a
  ``(k, N)`` array, so every operation is vectorized over the runs.

Both give bit-identical results for the same inputs, so a batch of N identical scenarios
equals the single run exactly: a transcendental function of the scalar backend is ``math``'s
(5-20x faster on a float) where it gives numpy's bits on this machine, else numpy's own.
Numpy computes exp, pow, atan2 and asin of float64 with the C library where the CPU has no
AVX-512 (as ``math`` does), and with SIMD code of its own, whose last bits differ, where it
has; which one is checked at import on a fixed sample of arguments (:func:`_math_agrees`).
Where ``math``'s raises or gives a NaN, numpy's answer is returned. tanh is numpy's everywhere
(its own SIMD code on AVX2 too). sin and cos are ``math``'s unwrapped where they agree: of an
infinite angle they raise ValueError where numpy gives nan (as before the check; a run's state
is checked finite after every step).

Type hints name these forms: :data:`Value` (one component), :data:`Vector` (a vector of them)
and :data:`Backend` (``xp``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any, Self

import numpy as np

#: One component of the backend's numbers: a float (one run) or an ``(N,)`` ndarray (batch).
#: Deliberately ``Any``: a tighter type would be wrong for one of the two backends.
Value = Any
#: A vector of k components: a list (or tuple) of k floats (one run); a ``(k, N)`` ndarray,
#: or a list (or tuple) of k components, each an ``(N,)`` ndarray or a float (batch).
Vector = Any


def _bits(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=float).view(np.int64)


def _math_agrees(np_f: Any, math_f: Any, *args: np.ndarray) -> bool:
    """Whether ``math_f`` gives ``np_f``'s bits on every sample of ``args`` (arrays of one
    length): numpy on arrays of the lengths its SIMD loops split differently, and on Python
    floats (the path the scalar backend took before)."""
    values = list(zip(*(a.tolist() for a in args)))
    mine = _bits([math_f(*v) for v in values])
    for n in (1, 3, 8, 17, len(values)):
        if not np.array_equal(mine[:n], _bits(np_f(*(a[:n] for a in args)))):
            return False
    return np.array_equal(mine[:64], _bits([float(np_f(*v)) for v in values[:64]]))


def _agreement() -> dict[str, bool]:
    """Per function, whether ``math``'s gives numpy's bits here: on 1,024 arguments spread over
    the ranges the core calls it on (a fixed sample; where numpy uses SIMD code of its own, some
    5 % of arguments differ in the last bit, so a differing implementation is seen at once)."""
    rng = np.random.default_rng(20261224)
    n = 1024
    x = np.exp(rng.uniform(-12.0, 5.0, n))           # |e|, |s|: from ~1e-5 to ~150
    return {
        "sin": _math_agrees(np.sin, math.sin, rng.uniform(-7.0, 7.0, n)),
        "cos": _math_agrees(np.cos, math.cos, rng.uniform(-7.0, 7.0, n)),
        "exp": _math_agrees(np.exp, math.exp, rng.uniform(-60.0, 5.0, n)),
        "power": _math_agrees(np.power, math.pow, x, rng.uniform(-1.0, 2.0, n)),
        "arctan2": _math_agrees(np.arctan2, math.atan2, rng.normal(size=n), rng.normal(size=n)),
        "arcsin": _math_agrees(np.arcsin, math.asin, rng.uniform(-1.0, 1.0, n)),
    }


#: per transcendental function, whether the scalar backend calls ``math``'s (it gives numpy's
#: bits on this machine) rather than numpy's
MATH_AGREES = _agreement()


def _math_first(math_f: Any, numpy_f: Any, raises: Any = ()) -> Any:
    """``math_f``, with ``numpy_f``'s answer (a float) where it raises ``raises`` (numpy's nan
    or inf) or gives a NaN (its sign bit: math.atan2 drops a NaN argument's sign, math.pow
    keeps a NaN base's, numpy the other way round)."""
    def f(*args: float) -> float:
        try:
            r = math_f(*args)
        except raises:
            return float(numpy_f(*args))
        return r if r == r else float(numpy_f(*args))
    return f


def _numpy_scalar(f: Any) -> Any:
    """numpy's ``f`` on floats, returning a float."""
    return lambda *args: float(f(*args))


def _chosen(name: str, numpy_f: Any, math_f: Any) -> Any:
    return math_f if MATH_AGREES[name] else _numpy_scalar(numpy_f)


#: the scalar power calls math.pow (see :meth:`_Scalar.power`)
_MATH_POW = MATH_AGREES["power"]


class _Scalar:
    name = "scalar"
    sin = staticmethod(_chosen("sin", np.sin, math.sin))
    cos = staticmethod(_chosen("cos", np.cos, math.cos))
    sqrt = staticmethod(math.sqrt)  # correctly rounded in both (IEEE 754)
    abs = staticmethod(abs)
    exp = staticmethod(_chosen("exp", np.exp, _math_first(math.exp, np.exp, OverflowError)))
    arctan2 = staticmethod(_chosen("arctan2", np.arctan2, _math_first(math.atan2, np.arctan2)))
    arcsin = staticmethod(_chosen("arcsin", np.arcsin,
                                  _math_first(math.asin, np.arcsin, ValueError)))   # |x| > 1

    # the builtins min and max, as their two-argument cases (the same result, NaN included:
    # the first argument unless the second is smaller or larger), at a third of their cost
    @staticmethod
    def minimum(a: float, b: float) -> float:
        return b if b < a else a

    @staticmethod
    def maximum(a: float, b: float) -> float:
        return b if b > a else a

    @staticmethod
    def power(x: float, y: float) -> float:
        # numpy's fast paths for a scalar exponent (its square, sqrt and reciprocal, not pow:
        # pow's last bit differs from them on some 1 in 1,000 arguments), which math reproduces
        # exactly; numpy's own answer where Python raises or numpy's NaN has another sign
        if y == 2.0:
            return x * x
        if y == 0.5:
            return math.sqrt(x) if x >= 0.0 else float(np.power(x, y))
        if y == -1.0:
            return 1.0 / x if x != 0.0 else float(np.power(x, y))
        if _MATH_POW:
            # _math_first's rule, written out: the most called function of a step (18 calls),
            # where its closure's argument tuple would cost some 70 ns a call
            try:
                r = math.pow(x, y)
            except (ValueError, OverflowError):     # a negative base to a fractional power,
                return float(np.power(x, y))       # 0 to a negative one: numpy's nan or inf
            if r == r:
                return r
        return float(np.power(x, y))

    tanh = staticmethod(_numpy_scalar(np.tanh))     # numpy's own SIMD code on AVX2 too

    @staticmethod
    def sign(x: float) -> float:
        return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0 * x)

    @staticmethod
    def clip(x: float, lo: float, hi: float) -> float:
        # min(max(x, lo), hi) as numpy computes it (also when lo > hi, and NaN passes through)
        x = lo if x < lo else x
        return hi if x > hi else x

    @staticmethod
    def where(cond: bool, a: float, b: float) -> float:
        return a if cond else b

    @staticmethod
    def any(cond: Any) -> bool:
        """Whether ``cond`` holds for some run (here: the one)."""
        return bool(cond)

    @staticmethod
    def vector(rows: Iterable[float]) -> list[float]:
        """Components -> a vector (here a list of floats)."""
        return list(rows)

    @staticmethod
    def rows(vec: Vector) -> Vector:
        """A vector (or an array row of a recorded block) -> its components."""
        return vec.tolist() if isinstance(vec, np.ndarray) else vec

    @staticmethod
    def axpy(x: Sequence[float], a: float, y: Sequence[float]) -> list[float]:
        """x + a*y, component-wise."""
        return [xi + a * yi for xi, yi in zip(x, y)]

    @staticmethod
    def rk4_sum(x: Sequence[float], h: float, k1: Sequence[float], k2: Sequence[float],
                k3: Sequence[float], k4: Sequence[float]) -> list[float]:
        """x + h*(k1 + 2 k2 + 2 k3 + k4), component-wise."""
        return [xi + h * (a + d + 2.0 * (b + c)) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]

    @staticmethod
    def isfinite_all(vec: Iterable[float]) -> bool:
        return all(math.isfinite(v) for v in vec)

    @staticmethod
    def param(values: Sequence[Any]) -> Any:
        """Per-run parameter values (a sequence over runs) -> the backend's form."""
        (v,) = values
        return np.asarray(v, float).tolist()


class _Array:
    name = "array"
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    sqrt = staticmethod(np.sqrt)
    abs = staticmethod(np.abs)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    exp = staticmethod(np.exp)

    @staticmethod
    def power(x: np.ndarray, y: Value) -> np.ndarray:
        out = np.power(x, y)
        if isinstance(y, np.ndarray) and y.ndim:
            # a per-run exponent: numpy's fast paths for 2, 0.5 and -1 (square, sqrt, reciprocal)
            # serve only an exponent shared by every element, so a run whose exponent is one of
            # them gets their bits here too, as alone (and as in a batch that shares it)
            for e, f in ((2.0, np.square), (0.5, np.sqrt), (-1.0, np.reciprocal)):
                hit = y == e
                if hit.any():
                    out = np.where(hit, f(x), out)
        return out

    arctan2 = staticmethod(np.arctan2)
    arcsin = staticmethod(np.arcsin)
    tanh = staticmethod(np.tanh)
    sign = staticmethod(np.sign)
    where = staticmethod(np.where)

    @staticmethod
    def any(cond: np.ndarray) -> bool:
        """Whether ``cond`` holds for some run of the batch."""
        return bool(np.any(cond))

    # numpy's clip ufunc itself (np.clip wraps it in Python): one pass instead of maximum then
    # minimum, and x where x equals a bound, as the scalar clip (maximum gives 0.0 for
    # max(-0.0, 0.0)); private in numpy 2.4 (requirements.txt pins it)
    clip = staticmethod(np._core.umath.clip)

    @staticmethod
    def vector(rows: Sequence[Value]) -> np.ndarray:
        try:
            return np.array(rows)
        except ValueError:    # some components are floats (constants): broadcast them
            return np.stack(np.broadcast_arrays(*rows))

    @staticmethod
    def rows(vec: np.ndarray) -> np.ndarray:
        return vec

    @staticmethod
    def axpy(x: np.ndarray, a: Value, y: np.ndarray) -> np.ndarray:
        return x + a * y

    @staticmethod
    def rk4_sum(x: np.ndarray, h: Value, k1: np.ndarray, k2: np.ndarray, k3: np.ndarray,
                k4: np.ndarray) -> np.ndarray:
        return x + h * (k1 + k4 + 2.0 * (k2 + k3))

    @staticmethod
    def isfinite_all(vec: np.ndarray) -> np.ndarray:
        return np.isfinite(vec).all(axis=0)

    @staticmethod
    def param(values: Sequence[Any]) -> np.ndarray:
        a = np.asarray(values, float)
        return np.moveaxis(a, 0, -1).copy()


#: a backend: :data:`SCALAR` or :data:`ARRAY`
Backend = _Scalar | _Array

SCALAR = _Scalar()
ARRAY = _Array()


def per_axis(xp: Backend, rows: Sequence[Sequence[float]]) -> tuple[Value, ...]:
    """Per-axis values of every run (``rows``: a sequence over runs of equal-length tuples) in
    the backend's form: per axis a float where every run has the same value, else an ``(N,)``
    array. (A shared exponent then takes numpy's scalar fast paths, e.g. x**0.5 = sqrt(x),
    exactly as a single run does, so a batch stays bit-identical.)"""
    values = np.array(rows, float)          # (N, axes)
    return tuple(float(col[0]) if (col == col[0]).all() else xp.param(col) for col in values.T)


class Component:
    """A stateful part of the loop (controller, observer) built for one run, its numbers floats
    (``Component(config, params, dt)``), or for N runs along the run axis, its numbers ``(N,)``
    arrays (``Component.batch(configs, params, dt)``, ``params`` from ``PlantParams.batch``).
    Both go through ``_build(configs, params, dt, xp, **options)``, one implementation."""

    def __init__(self, config: Any, params: Any, dt: float, **options: Any) -> None:
        self._build([config], params, dt, SCALAR, **options)

    @classmethod
    def batch(cls, configs: Iterable[Any], params: Any, dt: float, **options: Any) -> Self:
        """The component of a batch of runs, one configuration per run."""
        self = cls.__new__(cls)
        self._build(list(configs), params, dt, ARRAY, **options)
        return self

    def _build(self, configs: list[Any], params: Any, dt: float, xp: Backend,
               **options: Any) -> None:
        raise NotImplementedError

