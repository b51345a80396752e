"""One source per fact (issue 14): the facts that Python needs are read from the core, and
what Python derives from its own classes matches the core's list."""

from __future__ import annotations

import offsetquad as oq
from offsetquad import _core, params, sim


def test_the_result_arrays_are_the_cores_record_fields_in_order():
    assert sim.RESULT_ARRAYS == tuple(_core.RECORD_FIELDS)


def test_window_keys_and_tolerances_come_from_the_core():
    assert (sim.FINAL_WINDOW, sim.WINDOW_SLACK) == (_core.FINAL_WINDOW, _core.FINAL_WINDOW_TOL)
    assert params.PARAM_KEYS == tuple(_core.PARAMS_KEYS) == tuple(oq.Params.paper().to_dict())
