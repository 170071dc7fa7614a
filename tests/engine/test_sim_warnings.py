"""snakemj.engine.sim_warnings: MuJoCo's per-step warnings become one log line per batch."""

import logging

import numpy as np

from snakemj.engine import sim_warnings
from snakemj.engine.evaluate import evaluate
from snakemj.params import Controller, Robot

SMALL = Robot(n_links=8, half_length=0.05, mass=0.2, c_t=0.05, c_n=2.0)
GAITS = np.array([[0.5, 1.0, 2.0], [0.3, 0.5, 1.0]])  # alpha rad, beta rad, omega rad/s


def test_warning_kind_drops_the_time_and_the_degree_of_freedom() -> None:
    a = "Nan, Inf or huge value in QACC at DOF 2. The simulation is unstable. Time = 0.0017."
    b = "Nan, Inf or huge value in QACC at DOF 0. The simulation is unstable. Time = 0.0035."
    assert sim_warnings.warning_kind(a) == sim_warnings.warning_kind(b)
    assert "DOF" not in sim_warnings.warning_kind(a) and "Time" not in sim_warnings.warning_kind(a)


def test_a_diverging_batch_logs_one_line(caplog) -> None:
    with caplog.at_level(logging.WARNING):
        out = evaluate(GAITS, SMALL, controller=Controller(kp=1e5, kd=200.0), nthread=2)
    assert list(out.status) == ["unstable", "unstable"]
    assert not [r for r in caplog.records if r.name == "absl"]
    ours = [r for r in caplog.records if r.name == "snakemj"]
    assert len(ours) == 1
    message = ours[0].getMessage()
    assert "2 of 2 gaits" in message and "QACC" in message


def test_a_stable_batch_logs_nothing(caplog) -> None:
    with caplog.at_level(logging.WARNING):
        out = evaluate(GAITS, SMALL, nthread=1)
    assert list(out.status) == ["ok", "ok"]
    assert not [r for r in caplog.records if r.name in ("absl", "snakemj")]
    assert not sim_warnings.SOURCE.filters  # the filter is gone after the batch
