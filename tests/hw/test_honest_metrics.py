"""Measured and estimated joints are told apart in the summary and the log."""

from __future__ import annotations

import numpy as np

from flexctl.config.hw import HwConfig
from flexctl.hw.setup import make_bench
from flexctl.hw.bringup import _ListLog
from flexctl.hw.emulator import SimulatedBench


def test_unsensed_joints_have_no_measured_errors_and_the_log_says_which_is_which():
    # targets that move the unsensed joints 1, 5, 6 too
    hw = HwConfig.model_validate({"targets": [{"pose_deg": [20, 30, -30, 25, 10, 20], "hold_s": 1.0}],
                                  "lead_in_s": 0.5})
    sim = SimulatedBench(hw, np.random.default_rng(0))
    bench = make_bench(hw, "pd", sim.arm, sim.sensors, clock=sim.clock, sleep=sim.sleep)
    log = _ListLog(bench.columns())
    res = bench.run(log)
    assert res.status == "completed"
    joints = res.to_dict()["joints"]
    for j in joints:
        if j["joint"] in (2, 3, 4):
            assert j["measured"] and j["source"] == "sensors"
            assert j["steady_state_error_deg_max_abs"] is not None and j["segments"]
        else:
            assert not j["measured"] and "model" in j["source"]
            assert j["steady_state_error_deg_max_abs"] is None and j["segments"] == []
            assert j["estimated"]["steady_state_error_deg_max_abs"] is not None  # the model's figure, apart
    cols = log.as_columns()
    assert [int(cols[f"q{j}_measured"][-1]) for j in range(1, 7)] == [0, 1, 1, 1, 0, 0]
