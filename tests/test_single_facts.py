"""Issue 14, one source per fact in the Python package: the final error is the core's, the
run defaults are the core's signature, one TOML line scanner, ``Params`` is documented by the
core, and the scenario schema's copies of run-time core checks accept and refuse exactly what
the core does."""

from __future__ import annotations

import math

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import sim

P = oq.Params.paper()


def _ctrl():
    return oq.OffsetController(P, oq.Circle())


def _bits(x: float) -> str:
    return float(x).hex()


# ---------------------------------------------------------------------------------------
# the final error: computed once, by the core
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("duration, kw", [(7.0, {}), (6.0, {"record_every": 3}),
                                          (5.5, {"cable": "hybrid"}), (0.02, {})])
def test_simulate_and_simulate_many_give_the_same_final_error_bits(duration, kw):
    one = oq.simulate(P, _ctrl(), duration=duration, warn=False, **kw)
    many = oq.simulate_many(P, _ctrl(), oq.paper_initial_state()[None], duration=duration, warn=False, **kw)
    assert _bits(one.final_error) == _bits(many.final_error[0])
    assert _bits(one.final_error_std) == _bits(many.final_error_std[0])
    # the Python formula (for a result without the field) gives the core's bits
    mean, std = sim.final_error(one.t, one.load_error)
    assert (_bits(mean), _bits(std)) == (_bits(one.final_error), _bits(one.final_error_std))
    # and is independent of NumPy's pairwise sums only in the last bits: same value to
    # rounding (a 5 s window holds <= 5001 samples of O(1) m; the sums differ by at most
    # ~n eps relative)
    tail = one.load_error[sim.final_window(one.t)]
    assert math.isclose(mean, float(np.mean(tail)), rel_tol=len(tail) * 2.3e-16)
    assert math.isclose(std, float(np.std(tail)), rel_tol=len(tail) * 1e-15, abs_tol=1e-300)


def test_python_final_error_on_an_empty_record_is_nan():
    assert all(math.isnan(x) for x in sim.final_error(np.array([]), np.array([])))


def test_a_result_without_the_field_gets_the_same_bits():
    one = oq.simulate(P, _ctrl(), duration=6.0, warn=False)
    raw = {k: getattr(one, k) for k in sim.RESULT_ARRAYS}      # a user-built result: no final_error
    rebuilt = sim.SimResult._from_raw(raw)
    assert (_bits(rebuilt.final_error), _bits(rebuilt.final_error_std)) == (
        _bits(one.final_error), _bits(one.final_error_std))


def test_the_plot_label_uses_the_results_final_error():
    from offsetquad import plotting

    one = oq.simulate(P, _ctrl(), duration=6.0, warn=False)
    assert plotting._label_final_error(one) == f"final error {one.final_error:.3g} m"
    as_dict = {k: getattr(one, k) for k in sim.RESULT_ARRAYS}   # no field: the same formula
    assert plotting._label_final_error(as_dict) == f"final error {one.final_error:.3g} m"
