"""Shared fixtures: random parameters and states, the rust/numpy parity fixture, and the
rounding bounds that every tolerance near machine precision is derived from."""

from __future__ import annotations

import types

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import reference as ref
from offsetquad.params import OFFSETS

# The paper's two offsets (Table II): lateral r1 and vertical r2, from their one source.
R1, R2 = OFFSETS["r1"], OFFSETS["r2"]

# --- rounding bounds (issue 12) ---------------------------------------------------------
# NumPy dispatches other SIMD kernels (and OpenBLAS other gemm/dot kernels) on other CPUs, so
# results differ in the last bits between machines: a tolerance near eps must come from the
# operation count, never from what passed on one machine. The audit that found every such
# tolerance (tests, Rust #[cfg(test)] modules, doctests, examples run by tests):
#   grep -rnE '1e-1[3-9]|e-1[3-9]\b|EPSILON|finfo|ulp|array_equal|assert_eq!\(.*f64' \
#       tests/ rust/src examples --include='*.py' --include='*.rs'
# The tests using these bounds carry @pytest.mark.rounding and are re-run with NumPy's SIMD
# dispatch disabled by tests/test_rounding_cpu.py.
EPS = float(np.finfo(float).eps)  # 2.2e-16: one ulp of 1.0


def rounding_bound(n_ops: float, magnitude: float = 1.0, factor: float = 4.0) -> float:
    """``factor * n_ops * eps * magnitude``: the rounding error of ``n_ops`` chained float64
    operations on numbers of size ``magnitude`` (each rounds by <= eps/2 relative; a k-term dot
    product counts k, a norm k + 1). ``factor`` (4 unless stated) covers other summation orders,
    FMA contraction and SIMD kernels, and the two sides of a comparison each rounding."""
    return factor * n_ops * EPS * magnitude


# A unit vector after one normalisation (norm 4 + division 1), checked by another norm (4).
UNIT_NORM_TOL = rounding_bound(9)
# R^T R - I after one projection onto SO(3): the orthogonality of the SVD factors U, V (3 each,
# LAPACK's p(n) eps for n = 3), their product U D V^T (3-term dots, 3), the check R^T R (3);
# |R| = 1; factor 8 for LAPACK's Givens/Householder sweeps (or the Rust Newton-Schulz pass).
ORTHO_TOL = rounding_bound(12, factor=8.0)


# A frame b1 = -b3 x (b3 x b1d)/|b3 x b1d|, b2 = b3 x b1 built from a normalised b3 (9): two
# crosses (3 each), a norm and its inverse power (4 + 2), a product (1), b2's cross (3), the
# check R^T R or b2 . e1 (3): 27 ops on unit vectors.
FRAME_ORTHO_TOL = rounding_bound(27)
# det R - 1 of such a frame: 3/2 of its orthogonality error plus a 3x3 LU determinant (9).
FRAME_DET_TOL = 1.5 * FRAME_ORTHO_TOL + rounding_bound(9)


def tangent_tol(omega_norm: float) -> float:
    """|omega . q| after the tangent projection omega - (omega . q) q: the dot (3), scale and
    subtract (2), q's own unit-norm error (9) and the check dot (3), all times |omega|."""
    return rounding_bound(17, omega_norm)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (QR of a Gaussian matrix, sign-fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def physical_inertia(rng: np.random.Generator, mass: float) -> np.ndarray:
    """A full (non-diagonal) inertia of a real mass distribution (triangle inequality holds,
    as MuJoCo requires)."""
    A = rng.normal(size=(3, 3)) * 0.1
    spread = A @ A.T + 1e-3 * np.eye(3)   # second moments of the mass distribution, m^2
    return mass * (np.trace(spread) * np.eye(3) - spread)


def random_params(rng: np.random.Generator, kind: str = "any", physical: bool = False) -> oq.Params:
    """Random physical parameters: non-diagonal inertia, zero/small/large offsets.
    ``physical``: the inertia of a real mass distribution (``physical_inertia``)."""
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
    quad_mass = rng.uniform(0.2, 3.0)
    if physical:
        inertia = physical_inertia(rng, quad_mass)
    return oq.Params(quad_mass=quad_mass, load_mass=rng.uniform(0.01, 2.0),
                     inertia=inertia, cable_length=rng.uniform(0.2, 3.0), offset=offset,
                     gravity=rng.uniform(1.0, 12.0))


def random_state(rng: np.random.Generator, speed: float = 1.0) -> np.ndarray:
    """A random taut state on the manifold (unit q, omega perpendicular to q, R in SO(3)),
    packed with NumPy (the NumPy arms of the parity tests never call Rust)."""
    q = rng.normal(size=3)
    q /= np.linalg.norm(q)
    w = speed * rng.normal(size=3)
    w -= w.dot(q) * q
    return ref.pack(rng.normal(size=3), speed * rng.normal(size=3), q, w,
                    random_rotation(rng), speed * rng.normal(size=3))


def random_taut_state(rng: np.random.Generator, rate: float = 1.0, below: bool = False) -> np.ndarray:
    """A random taut state built with NumPy only (the reference's tests never call Rust):
    load 3 m up on average, unit q, omega perpendicular to q (rad/s, scale ``rate``), a
    random attitude. ``below``: q in the lower hemisphere (the load below S)."""
    q = rng.normal(size=3)
    if below:
        q[2] = -abs(q[2])
    q /= np.linalg.norm(q)
    omega = rng.normal(size=3) * rate
    omega -= (omega @ q) * q
    return ref.pack(rng.normal(size=3) + 3 * ref.E3, rng.normal(size=3), q, omega,
                    random_rotation(rng), rng.normal(size=3) * rate)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


_IMPLS = {
    "rust": types.SimpleNamespace(
        name="rust", derivative=oq.derivative, tension=oq.tension, step=oq.step,
        energy=oq.energy, quad_position=oq.quad_position, quad_velocity=oq.quad_velocity,
        linear_momentum=oq.linear_momentum, angular_momentum=oq.angular_momentum,
        hover_state=oq.hover_state),
    "numpy": types.SimpleNamespace(
        name="numpy", derivative=ref.derivative, tension=ref.tension, step=ref.step,
        energy=ref.energy, quad_position=ref.quad_position, quad_velocity=ref.quad_velocity,
        linear_momentum=ref.linear_momentum, angular_momentum=ref.angular_momentum,
        hover_state=ref.hover_state),
}


@pytest.fixture(params=sorted(_IMPLS))
def impl(request) -> types.SimpleNamespace:
    """Every physics test runs against the Rust core and the NumPy reference."""
    return _IMPLS[request.param]


# --- helpers shared by several test files (issue 14: one definition each) --------------------

class Line:
    """A Python trajectory moving along e1 at 1 m/s forever: neither periodic nor at rest."""

    def derivatives(self, t):
        d = np.zeros((7, 3))
        d[0] = (t, 0, 0)
        d[1] = (1, 0, 0)
        return d


class PyPaperCircle:
    """The paper's circle defined in Python: a controller built on it calls back into Python
    for every reference (the vector env falls back to per-copy controllers; a batch's rows
    call it from the team's helper threads)."""

    def __init__(self):
        self.c = oq.Circle(3.0, 0.3)

    def derivatives(self, t):
        return self.c.derivatives(t)

    def position(self, t):
        return self.c.position(t)


def write_spec(tmp_path_factory, name: str, text: str) -> str:
    """Writes a sweep spec `text` to a fresh temporary directory; returns its path."""
    path = tmp_path_factory.mktemp("spec") / name
    path.write_text(text)
    return str(path)


def dask_client(n_workers: int):
    """A Dask client on a LocalCluster of `n_workers` processes (one thread each), closed
    after use: `yield from dask_client(2)` in a fixture."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=n_workers, processes=True, threads_per_worker=1, dashboard_address=None)
    with Client(cluster) as c:
        yield c
    cluster.close()


def step_vector_envs(vec, ref, n: int, steps: int, seeds=(11, 3), check=None):
    """Resets the vector env `vec` and the reference `ref` (a SyncVectorEnv of n single envs)
    with one seed, steps both with the same random actions, and asserts that observations,
    rewards, terminations and truncations agree exactly; `check(got, want)` checks more.
    Returns the counts (terminated, truncated)."""
    o1, _ = vec.reset(seed=seeds[0])
    o2, _ = ref.reset(seed=seeds[0])
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(seeds[1])
    ends = np.zeros(2, dtype=int)
    for _ in range(steps):
        a = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        got, want = vec.step(a), ref.step(a)
        for x, y in zip(got[:4], want[:4]):
            np.testing.assert_array_equal(x, y)
        if check is not None:
            check(got, want)
        ends += [got[2].sum(), got[3].sum()]
    return ends
