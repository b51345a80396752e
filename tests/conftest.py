"""Shared fixtures: random parameters and states, and the rust/numpy parity fixture."""

from __future__ import annotations

import types

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import reference as ref


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (QR of a Gaussian matrix, sign-fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def random_params(rng: np.random.Generator, kind: str = "any") -> oq.Params:
    """Random physical parameters: non-diagonal inertia, zero/small/large offsets."""
    a = rng.uniform(0.5, 2.0, size=3) * 10.0 ** rng.uniform(-3.5, -1.5)
    rot = random_rotation(rng)
    inertia = rot @ np.diag(a) @ rot.T
    inertia = 0.5 * (inertia + inertia.T)
    if kind == "zero":
        offset = np.zeros(3)
    elif kind == "large":
        offset = rng.uniform(-0.5, 0.5, size=3)
    else:
        offset = rng.choice([0.0, 0.01, 0.1, 0.4]) * rng.normal(size=3)
    return oq.Params(quad_mass=rng.uniform(0.2, 3.0), load_mass=rng.uniform(0.01, 2.0),
                     inertia=inertia, cable_length=rng.uniform(0.2, 3.0), offset=offset,
                     gravity=rng.uniform(1.0, 12.0))


def random_state(rng: np.random.Generator, speed: float = 1.0) -> np.ndarray:
    """A random taut state on the manifold (unit q, omega perpendicular to q, R in SO(3))."""
    q = rng.normal(size=3)
    q /= np.linalg.norm(q)
    w = speed * rng.normal(size=3)
    w -= w.dot(q) * q
    return oq.state(rng.normal(size=3), speed * rng.normal(size=3), q, w,
                    random_rotation(rng), speed * rng.normal(size=3))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


_IMPLS = {
    "rust": types.SimpleNamespace(
        name="rust", derivative=oq.derivative, tension=oq.tension, step=oq.step,
        energy=oq.energy, quad_position=oq.quad_position, quad_velocity=oq.quad_velocity,
        linear_momentum=oq.linear_momentum, angular_momentum=oq.angular_momentum),
    "numpy": types.SimpleNamespace(
        name="numpy", derivative=ref.derivative, tension=ref.tension, step=ref.step,
        energy=ref.energy, quad_position=ref.quad_position, quad_velocity=ref.quad_velocity,
        linear_momentum=ref.linear_momentum, angular_momentum=ref.angular_momentum),
}


@pytest.fixture(params=sorted(_IMPLS))
def impl(request) -> types.SimpleNamespace:
    """Every physics test runs against the Rust core and the NumPy reference."""
    return _IMPLS[request.param]
