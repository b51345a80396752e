"""oq.ControllerBatch (issue 15 item 5): N controllers in one call equal N separate
controllers bit for bit, for every controller kind, serial and on threads; errors name the
row and advance no memory; the vector environment's Rust step equals N single environments
with enough copies to run on threads, and with a trajectory defined in Python."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import PyPaperCircle, step_vector_envs
from test_controller_memory import KINDS, P, _start, controllers

import offsetquad as oq
from offsetquad.envs import OffsetQuadLoadEnv, OffsetQuadLoadVectorEnv


def _states(kind, n, rng):
    """n states near the kind's start (the load moved, the body turned), on the manifold."""
    s0 = _start(kind)
    out = []
    for _ in range(n):
        x = oq.unpack(s0)
        R = np.asarray(x.R)
        a = rng.normal(size=3) * 0.05
        k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        out.append(oq.state(np.asarray(x.x_load) + rng.normal(size=3) * 0.1, x.v_load, x.q, x.omega,
                            (np.eye(3) + k) @ R, np.asarray(x.Omega) + rng.normal(size=3) * 0.1,
                            project=True))
    return np.array(out)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("kind", KINDS)
def test_batch_equals_separate_controllers(kind, threads):
    n = 70                                          # above the parallel threshold (64)
    rng = np.random.default_rng(15)
    batch = oq.ControllerBatch(controllers()[kind](), n, threads=threads)
    singles = [controllers()[kind]() for _ in range(n)]
    for k in range(3):
        states = _states(kind, n, rng)
        t = 0.01 * k + 1e-3 * np.arange(n)
        dt = None if k == 1 else 0.01
        f, m = batch.compute(t, states, dt=dt)
        assert f.shape == (n,) and m.shape == (n, 3)
        for i, c in enumerate(singles):
            fi, mi = c.compute(t[i], states[i], dt=dt)
            assert f[i] == fi and np.array_equal(m[i], mi), f"{kind}: system {i} at sample {k}"
            mem, want = batch.memory(i), c.memory
            assert (mem["W2c"] is None) == (want["W2c"] is None)
            if want["W2c"] is not None:
                assert np.array_equal(mem["W2c"], want["W2c"])


def test_shared_time_reset_and_errors():
    n = 5
    batch = oq.ControllerBatch(oq.OffsetController(P, oq.Circle(3.0, 0.3)), n)
    assert len(batch) == n
    states = np.tile(oq.paper_initial_state(), (n, 1))
    f1, _ = batch.compute(0.2, states)
    f2, _ = batch.compute(0.2, states)
    assert np.array_equal(f1, f1[0] * np.ones(n))       # same inputs, same outputs
    assert not np.array_equal(f1, f2)                    # the memory (W2c) advanced
    batch.reset()
    assert np.array_equal(batch.compute(0.2, states)[0], f1)
    bad = states.copy()
    bad[3, 6] = 2.0                                      # q of system 3 not unit
    before = [batch.memory(i)["W2c"].copy() for i in range(n)]
    with pytest.raises(ValueError, match=r"states\[3\]: q"):
        batch.compute(0.3, bad)
    assert all(np.array_equal(batch.memory(i)["W2c"], before[i]) for i in range(n))
    rows = np.zeros(n, dtype=bool)
    rows[1] = True
    batch.reset(rows)
    assert batch.memory(1)["W2c"] is None and batch.memory(0)["W2c"] is not None
    for args, kind, match in [((0.0, states[:3]), ValueError, "states must have shape"),
                              ((np.zeros(4), states), ValueError, "t must be"),
                              ((np.nan, states), ValueError, r"^t must be finite, got NaN$"),
                              ((np.array([0, 0, np.inf, 0, 0.0]), states), ValueError,
                               r"^t\[2\] must be finite, got inf$"),
                              ((0.0, states.astype(complex)), TypeError, "states")]:
        with pytest.raises(kind, match=match):
            batch.compute(*args)
    with pytest.raises(ValueError, match="dt"):
        batch.compute(0.0, states, dt=-1.0)
    with pytest.raises(ValueError, match="n"):
        oq.ControllerBatch(oq.OffsetController(P, oq.Circle(3.0, 0.3)), 0)
    with pytest.raises(TypeError, match="controller"):
        oq.ControllerBatch(lambda t, s: (0.0, np.zeros(3)), 3)
    # A batch of one: a (1,) time array's entry is t[0], a number is t.
    one = oq.ControllerBatch(oq.OffsetController(P, oq.Circle(3.0, 0.3)), 1)
    with pytest.raises(ValueError, match=r"^t\[0\] must be finite, got NaN$"):
        one.compute(np.array([np.nan]), states[:1])
    with pytest.raises(ValueError, match=r"^t must be finite, got -inf$"):
        one.compute(-np.inf, states[:1])


@pytest.mark.parametrize("threads", [1, 2])
def test_a_refused_reference_names_the_time_not_a_state(threads):
    """A reference the controller refuses (a 3 m circle at 2 Hz is too fast for the paper's
    offset) is the time's fault: with a shared t the message is the refusal itself (no
    `states[0]:`), with the rows' own times it names `t[i]`, the first refused row's."""
    n = 70                                          # above the parallel threshold
    batch = oq.ControllerBatch(oq.OffsetController(P, oq.Circle(3.0, 2.0)), n, threads=threads)
    states = np.tile(oq.paper_initial_state(), (n, 1))
    with pytest.raises(ValueError) as e:
        batch.compute(0.25, states)
    msg = str(e.value)
    assert msg.startswith("the flat reference at t = 0.25 must be defined, got none: "), msg
    assert "did not converge" in msg and "states[" not in msg
    with pytest.raises(ValueError, match=r"^t\[0\]: the flat reference at t = 0.25 must be defined"):
        batch.compute(np.full(n, 0.25), states)
    # A batch of one: a (1,) array is the row's own time, t[0], as for n > 1; a number is t.
    one = oq.ControllerBatch(oq.OffsetController(P, oq.Circle(3.0, 2.0)), 1, threads=threads)
    with pytest.raises(ValueError, match=r"^t\[0\]: the flat reference at t = 0.25 must be defined"):
        one.compute(np.array([0.25]), states[:1])
    with pytest.raises(ValueError, match=r"^the flat reference at t = 0.25 must be defined"):
        one.compute(0.25, states[:1])



def _same_infos(got, want):
    """The per-copy infos agree where they are set (the masks `_key`)."""
    for key in ("tension", "thrust", "moment", "failed"):
        mask = got[4][f"_{key}"]
        if key not in want[4]:                      # every copy was reset this step
            assert not mask.any()
            continue
        np.testing.assert_array_equal(mask, want[4][f"_{key}"])
        np.testing.assert_array_equal(got[4][key][mask], np.asarray(want[4][key])[mask])


@pytest.mark.parametrize("kwargs", [{}, {"action_mode": "direct", "moment_scale": 0.5},
                                    {"controller": "zero_offset", "hold_compensation": True},
                                    {"trajectory": "python"}])
def test_vector_env_on_threads_equals_single_envs(kwargs):
    """70 copies (the Rust step on threads): identical to SyncVectorEnv over single envs,
    through crashes, time limits and autoresets."""
    if kwargs.get("trajectory") == "python":
        kwargs = {"trajectory": PyPaperCircle()}
    n, kw = 70, dict(max_episode_steps=12, init_noise=(0.5, 0.5, 20.0, 20.0), substeps=3, **kwargs)
    vec = OffsetQuadLoadVectorEnv(num_envs=n, **kw)
    assert (vec.stepper is None) == ("trajectory" in kwargs)
    ref = gym.vector.SyncVectorEnv([lambda: OffsetQuadLoadEnv(**kw) for _ in range(n)])
    ends = step_vector_envs(vec, ref, n, 30, seeds=(5, 4), check=_same_infos)
    assert ends[1] > 0


def _raises_late(t):
    """A Python trajectory (x_L^d and its derivatives, all zero) that raises after 0.5 s."""
    if t > 0.5:
        raise RuntimeError(f"boom at t = {t}")
    return np.zeros((7, 3))


@pytest.mark.parametrize("threads", [1, 2, None])
def test_a_python_trajectorys_exception_is_the_lowest_failing_rows(threads):
    """The rows run on any threads in any order: of the rows whose Python trajectory raised,
    the lowest one's exception is raised (noted with its row), and where a lower row failed
    otherwise (a bad state), that row's error is, not another row's exception."""
    n = 300
    batch = oq.ControllerBatch(oq.OffsetController(P, _raises_late), n, threads=threads)
    states = np.tile(oq.paper_initial_state(), (n, 1))
    times = np.full(n, 0.1)
    times[[3, n // 2, n - 1]] = (0.6, 0.7, 0.9)
    for _ in range(20):
        with pytest.raises(RuntimeError) as e:
            batch.compute(times, states)
        assert str(e.value) == "boom at t = 0.6"
        assert any(note.startswith("raised by the Python callback for t[3]: ") for note in e.value.__notes__)
    bad = states.copy()
    bad[1, 3] = np.nan
    for _ in range(20):
        with pytest.raises(ValueError, match=r"^states\[1\]: state\[3\] must be finite, got NaN$"):
            batch.compute(times, bad)
    assert all(batch.memory(i)["W2c"] is None for i in range(n))


def test_controller_batch_repr_names_its_controller_size_and_threads():
    p = oq.Params.paper()
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3))
    assert repr(oq.ControllerBatch(c, 4)) == f"ControllerBatch({c!r}, n=4, threads=None)"
    assert repr(oq.ControllerBatch(c, 2, threads=1)) == f"ControllerBatch({c!r}, n=2, threads=1)"
