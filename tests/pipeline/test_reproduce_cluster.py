"""``reproduce`` on a two-process Dask LocalCluster bound to loopback, against the local run.

The grid, NSGA-II on the simulation and the model's reference front go through the
cluster's evaluator; the summary, the grid and the fronts must equal the local run's bit
for bit, also when a worker process is killed in the middle of the grid.
"""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from snakemj.cli import build_parser, main  # noqa: E402
from snakemj.cli.cluster import evaluator_from  # noqa: E402
from snakemj.engine.distributed import SCHEDULER_ENV, DaskEvaluator  # noqa: E402
from snakemj.engine.evaluation import FIELDS  # noqa: E402
from snakemj.engine.evaluators import LocalEvaluator  # noqa: E402
from snakemj.params import SearchSpace, Simulation  # noqa: E402
from snakemj.pipeline.reference_study import ReferenceSettings  # noqa: E402
from snakemj.pipeline.reproduce import ReproduceConfig, reproduce  # noqa: E402
from snakemj.study.grid import GridSpec  # noqa: E402
from snakemj.study.reference import RefineSettings  # noqa: E402

TINY = GridSpec(alpha_step_deg=29.0, beta_step_deg=58.0, omega_step=0.25,
                space=SearchSpace(omega=(4.25, 5.0)))  # 4 x 4 x 4
CHEAP = Simulation(settle_time=0.2, max_cycles=2)  # short settling, at most 2 cycles
# The model's reference only (the perfect-tracking stages stay local whatever the evaluator).
MODEL_REFERENCE = ReferenceSettings(
    studies=False, kinematic_reference=False, densify=False,
    refine_model=RefineSettings(n_targets=2, maxiter=2, max_passes=1, fd_step=5e-3,
                                ftol=5e-4, ctol=3e-4, prefetch=True))
MUJOCO_RUN = ReproduceConfig(
    grid=TINY, backend="mujoco", ground="viscous", sim=CHEAP, compare_backend=None,
    pa_seeds=(0,), pa_pop=12, pa_gen=6, study_pop0=6, study_gen0=4, study_max_cycles=2,
    as_seeds=(0,), as_pop=6, as_gen=4, reference=MODEL_REFERENCE,
)
CHUNK = 8  # grid gaits per batch: 8 tasks per grid, so that a killed worker holds some
# What differs between two runs of the same numbers: the clocks and the machine.
RUN_KEYS = ("wall_time_s", "machine", "machine_when_computed")


@pytest.fixture(scope="module")
def client(cluster):
    with distributed.Client(cluster, set_as_default=False) as c:
        c.wait_for_workers(2, timeout=60)
        yield c


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    return reproduce(MUJOCO_RUN, tmp_path_factory.mktemp("local"), nthread=2,
                     chunk_size=CHUNK)


def numbers(summary) -> str:
    """The summary without its clocks and machine figures, as canonical JSON."""
    return json.dumps({k: v for k, v in summary.items() if k not in RUN_KEYS}, sort_keys=True)


def assert_same_run(got, local) -> None:
    assert numbers(got.summary) == numbers(local.summary)
    for f, case in local.cases.items():
        other = got.cases[f]
        for name in FIELDS:
            np.testing.assert_array_equal(other.grid.fields[name], case.grid.fields[name],
                                          err_msg=f"{f} grid {name}")
        np.testing.assert_array_equal(other.grid.status, case.grid.status)
        for a, b in zip(other.as_runs, case.as_runs, strict=True):
            np.testing.assert_array_equal(a.X, b.X)
            np.testing.assert_array_equal(a.front, b.front)
        ref, local_ref = got.references[f].model, local.references[f].model
        np.testing.assert_array_equal(ref.front, local_ref.front)


def test_reproduce_on_a_cluster_equals_the_local_run(cluster, local_run, tmp_path) -> None:
    with DaskEvaluator(cluster.scheduler_address) as evaluator:
        got = reproduce(MUJOCO_RUN, tmp_path, nthread=2, chunk_size=CHUNK,
                        evaluator=evaluator)
    assert_same_run(got, local_run)
    case = got.summary["cases"]["sliding"]
    assert case["evaluations"]["grid"] == 64 and case["grid_status"]
    assert set(got.references) == {"sliding", "rolling"}


def test_a_worker_killed_in_the_grid_loses_nothing(cluster, client, local_run,
                                                   tmp_path) -> None:
    killed: dict[str, object] = {}

    def kill_busiest(label: str, advance: int, total: int) -> None:
        if killed or not (label.startswith("grid") and advance):
            return
        processing = client.processing()
        address, keys = max(processing.items(), key=lambda kv: len(kv[1]))
        assert keys, f"no task in flight to lose: {processing}"
        nanny = next(w for w in cluster.workers.values() if w.worker_address == address)
        pid = nanny.process.process.pid
        os.kill(pid, signal.SIGKILL)
        killed.update(address=address, pid=pid, keys=list(keys), label=label)

    with DaskEvaluator(cluster.scheduler_address) as evaluator:
        got = reproduce(MUJOCO_RUN, tmp_path, nthread=2, chunk_size=CHUNK,
                        evaluator=evaluator, progress=kill_busiest)
    assert killed, "the worker was never killed"
    assert killed["label"] == "grid sliding (mujoco)"
    assert got.cases["sliding"].grid.complete and got.cases["rolling"].grid.complete
    assert_same_run(got, local_run)


# --- the command line ------------------------------------------------------------------

@pytest.mark.parametrize("command", [["reproduce", "--quick"], ["validate", "--only", "viscous"]])
def test_scheduler_option_chooses_the_evaluator(command, monkeypatch) -> None:
    monkeypatch.delenv(SCHEDULER_ENV, raising=False)
    parser = build_parser()
    assert isinstance(evaluator_from(parser.parse_args(command)), LocalEvaluator)
    given = evaluator_from(parser.parse_args(command + ["--scheduler", "head:8786"]))
    assert isinstance(given, DaskEvaluator) and given.address == "tcp://head:8786"
    monkeypatch.setenv(SCHEDULER_ENV, "tcp://from-env:9000")
    assert evaluator_from(parser.parse_args(command)).address == "tcp://from-env:9000"
    # An empty value runs here, whatever the environment says.
    assert isinstance(evaluator_from(parser.parse_args(command + ["--scheduler", ""])),
                      LocalEvaluator)


@pytest.mark.parametrize("command", [["reproduce", "--quick", "--no-progress"],
                                     ["validate", "--only", "viscous"]])
def test_scheduler_without_dask_names_the_extra(command, monkeypatch, capsys,
                                                tmp_path) -> None:
    monkeypatch.setitem(__import__("sys").modules, "distributed", None)
    if command[0] == "reproduce":
        command = command + ["--out", str(tmp_path)]
    assert main(command + ["--scheduler", "tcp://127.0.0.1:8786"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == 'snakemj: error: --scheduler needs distributed: pip install "snakemj[dask]"'


@pytest.mark.parametrize("command", [["reproduce", "--quick", "--no-progress"],
                                     ["validate", "--only", "viscous"]])
def test_malformed_scheduler_in_the_environment_is_one_line(command, monkeypatch, capsys,
                                                            tmp_path) -> None:
    monkeypatch.setenv(SCHEDULER_ENV, "head")
    if command[0] == "reproduce":
        command = command + ["--out", str(tmp_path)]
    assert main(command) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and SCHEDULER_ENV in err and "malformed" in err


@pytest.mark.slow
def test_quick_reproduce_command_on_a_cluster_equals_the_local_one(cluster, tmp_path,
                                                                   monkeypatch) -> None:
    """``snakemj reproduce --quick`` (MuJoCo's contact ground, every reference stage) with
    ``--scheduler`` writes the summary of the command without it."""
    monkeypatch.delenv(SCHEDULER_ENV, raising=False)
    common = ["reproduce", "--quick", "--no-progress", "--no-videos"]
    assert main(common + ["--out", str(tmp_path / "local")]) == 0
    assert main(common + ["--out", str(tmp_path / "cluster"),
                          "--scheduler", cluster.scheduler_address]) == 0
    local, got = (json.loads((tmp_path / d / "summary.json").read_text())
                  for d in ("local", "cluster"))
    for summary, folder in ((local, "local"), (got, "cluster")):  # each run's own folder
        assert summary["outputs"].pop("cache_dir") == str(tmp_path / folder / "cache")
    assert numbers(got) == numbers(local)
