"""Truncated Taylor series ("jets") for exact derivatives of normalised vectors."""

from __future__ import annotations

import numpy as np


class Jet:
    """Truncated Taylor series of a scalar or 3-vector function of time at one instant.

    ``c[k] = x^(k)(t) / k!`` for ``k = 0..K``; ``c`` has shape ``(K+1,)`` or ``(K+1, 3)``.
    Products are Cauchy products, truncated to the shorter operand.
    """

    def __init__(self, c):
        self.c = np.asarray(c, dtype=float)

    @classmethod
    def from_derivatives(cls, d):
        """Jet from derivatives ``d[k] = x^(k)``."""
        d = np.asarray(d, dtype=float)
        fact = np.cumprod(np.r_[1.0, np.arange(1, len(d))])
        return cls(d / fact.reshape((-1,) + (1,) * (d.ndim - 1)))

    @property
    def order(self):
        return len(self.c) - 1

    def derivative(self, n=0):
        """The n-th time derivative of the underlying function, ``n! c[n]``."""
        return float(np.prod(np.arange(1, n + 1))) * self.c[n]

    def d(self):
        """Jet of the time derivative (one order shorter): ``(k+1) c[k+1]``."""
        k = np.arange(1, len(self.c)).reshape((-1,) + (1,) * (self.c.ndim - 1))
        return Jet(k * self.c[1:])

    def squeeze(self):
        """Drop the trailing axis of length 1 that scalar products leave."""
        return Jet(self.c[:, 0]) if self.c.ndim == 2 and self.c.shape[1] == 1 else self

    def truncate(self, K):
        return Jet(self.c[: K + 1])

    def __add__(self, other):
        if isinstance(other, Jet):
            K = min(self.order, other.order)
            return Jet(self.c[: K + 1] + other.c[: K + 1])
        c = self.c.copy()
        c[0] = c[0] + other          # a constant only shifts the value
        return Jet(c)

    def __neg__(self):
        return Jet(-self.c)

    def __sub__(self, other):
        return self + (-other)

    def __mul__(self, other):
        if isinstance(other, Jet):
            return _cauchy(self, other, _scale)   # scalar x scalar or scalar x vector
        return Jet(self.c * other)

    __rmul__ = __mul__


def _antidiagonal_sum(K):
    """(K+1, (K+1)^2) matrix S with ``(S @ P.ravel())[k] = sum_{i+j=k} P[i, j]``."""
    i, j = np.indices((K + 1, K + 1))
    return (i + j == np.arange(K + 1)[:, None, None]).reshape(K + 1, -1).astype(float)


_SUM = [_antidiagonal_sum(K) for K in range(7)]


def _cauchy(a: Jet, b: Jet, op) -> Jet:
    """Cauchy product ``c_k = sum_{i+j=k} op(a_i, b_j)``, op bilinear and broadcasting."""
    K = min(a.order, b.order)
    x, y = a.c[: K + 1], b.c[: K + 1]
    pairs = op(x.reshape((K + 1, 1) + x.shape[1:]), y.reshape((1, K + 1) + y.shape[1:]))
    return Jet(_SUM[K] @ pairs.reshape((K + 1) ** 2, -1)).squeeze()


def _dot(a, b):
    return (a * b).sum(axis=-1)


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _scale(a, b):
    """Product of coefficients when at most one operand is a vector."""
    if a.ndim < b.ndim:
        return a[..., None] * b
    return a * b[..., None] if b.ndim < a.ndim else a * b


def jdot(a: Jet, b: Jet) -> Jet:
    """Scalar jet of ``a . b``."""
    return _cauchy(a, b, _dot)


def jcross(a: Jet, b: Jet) -> Jet:
    """Vector jet of ``a x b``."""
    return _cauchy(a, b, _cross)


def jpow(a: Jet, alpha: float) -> Jet:
    """Scalar jet of ``a^alpha`` (a[0] > 0), from ``a b' = alpha a' b`` with ``b = a^alpha``:
    ``k a_0 b_k = sum_{i=1..k} (alpha i - (k - i)) a_i b_{k-i}``."""
    c = a.c
    b = np.zeros_like(c)
    b[0] = c[0] ** alpha
    for k in range(1, len(c)):
        b[k] = sum((alpha * i - (k - i)) * c[i] * b[k - i] for i in range(1, k + 1)) / (k * c[0])
    return Jet(b)


def jnormalize(v: Jet) -> Jet:
    """Vector jet of ``v / |v|``."""
    return jpow(jdot(v, v), -0.5) * v

