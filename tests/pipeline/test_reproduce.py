"""Tests of snakemj.pipeline.reproduce, snakemj.output.report and ``snakemj reproduce``, end to end."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import CountingEvaluate

import snakemj.pipeline.reproduce as reproduce_module
import snakemj.study.grid as grid_module
from snakemj.cli import build_parser
from snakemj.engine.evaluate import evaluate
from snakemj.output.report import SUMMARY_KEYS, render_markdown, write_report
from snakemj.params import ParameterError, Robot, SearchSpace, Simulation
from snakemj.pipeline.reference_study import ReferenceSettings
from snakemj.pipeline.reproduce import (
    EvaluationStore,
    ReproduceConfig,
    reproduce,
    simulation_objective,
)
from snakemj.study.grid import GridSpec

TINY = GridSpec(alpha_step_deg=29.0, beta_step_deg=58.0, omega_step=0.25,
                space=SearchSpace(omega=(4.25, 5.0)))  # 4 x 4 x 4
WIRING = ReproduceConfig(
    grid=TINY, backend="kinematic", compare_backend="kinematic", pa_seeds=(0, 1), pa_pop=12,
    pa_gen=6, study_pop0=6, study_gen0=4, study_max_cycles=2, as_seeds=(0, 1), as_pop=6,
    as_gen=4, reference=ReferenceSettings.quick(),
)
NO_REFERENCE = ReferenceSettings(enabled=False)  # for the tests of the report's own stages




def _forbid(*args, **kwargs):
    raise AssertionError("evaluate must not be called: everything is cached")


@pytest.fixture(scope="module")
def wiring_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("wiring")
    return out, reproduce(WIRING, out)


def _fronts(result, method):
    return {f: [(r.X, r.front) for r in (c.pa if method == "PA" else c.as_runs)]
            for f, c in result.cases.items()}


def test_pipeline_end_to_end_writes_every_output(wiring_run) -> None:
    out, result = wiring_run
    assert set(result.cases) == {"sliding", "rolling"}
    for case in result.cases.values():
        assert case.grid.complete and len(case.known.power) >= 2
        assert len(case.pa) == 2 and len(case.as_runs) == 2
        assert [c.pop_size for c in case.study] == [6 * k for k in range(1, len(case.study) + 1)]
        assert all(r.n_evaluations == 6 * 4 for r in case.as_runs)
        assert 0 < case.as_simulated <= 2 * 6 * 4
    written = write_report(result, out)
    summary = json.loads((out / "summary.json").read_text())  # strict JSON: no NaN
    assert set(SUMMARY_KEYS) <= set(summary)
    case = summary["cases"]["sliding"]
    for key in ("metrics", "slopes", "ranges", "study", "as_settings", "evaluations", "compare",
                "drift"):
        assert key in case
    for method in ("PA", "AS"):
        assert set(case["metrics"][method]["table1"]) >= {"mse", "di", "s", "hv", "igd"}
        assert case["metrics"][method]["spread"]["mse"]["n"] >= 1
    assert case["evaluations"]["grid"] == 64 and case["evaluations"]["AS_per_seed"] == [24, 24]
    assert case["study"]["pop_size"] in (6, 12)
    assert {"seconds", "computed_seconds", "cached"} <= set(summary["wall_time_s"]["total"])
    assert any(k.startswith("grid sliding") for k in summary["wall_time_s"])
    # The second model is the same kinematic grid: its front and nodes agree exactly.
    assert case["compare"]["node_power_rel_diff"]["max"] == 0.0
    # A front against itself: zero up to the rounding of its interpolation (eq. 27).
    assert case["metrics"]["grid"]["mse"] == pytest.approx(0.0, abs=1e-12)
    md = (out / "report.md").read_text()
    for text in ("Table 1", "2.8592", "0.8505", "0.8418", "48", "3840", "9000", "Wall time"):
        assert text in md
    table = (out / "table1.csv").read_text().splitlines()
    assert table[0].startswith("friction,method,seed,MSE_W,DI,S") and len(table) == 5
    pngs = [p for k, p in written.items() if p.suffix == ".png"]
    assert len(pngs) >= 12 and all(p.read_bytes()[:4] == b"\x89PNG" for p in pngs)
    assert (out / "fronts" / "sliding_pa_seed0.csv").exists()
    assert (out / "cache").is_dir() and not list((out / "cache").glob(".*.tmp"))


def test_reference_stages_write_their_outputs(wiring_run) -> None:
    out, result = wiring_run
    write_report(result, out)
    summary = json.loads((out / "summary.json").read_text())
    for f in ("sliding", "rolling"):
        case = summary["cases"][f]
        assert {"reference", "table1_reference", "budget", "study_reference", "omega"} <= set(case)
        slope = case["reference"]["slope"]
        assert {"whole", "interior", "local"} <= set(slope)
        assert {"value", "spread", "fits_report", "by_range"} <= set(slope["whole"])
        assert {"samples", "worst_excess_pct", "share_below_0_2pct"} <= set(
            case["reference"]["optimality"])
        budget = case["budget"]
        assert budget["metric"] == "igd_plus" and "as_to_match_grid9000" in budget
        # Both readouts, every metric, the K-point floors and the population sweep.
        assert len(budget["as_archive"]) == len(budget["as"])
        for readout in ("population", "archive"):
            assert set(budget["match_grid9000"][readout]) == {
                "igd_plus", "gd_plus", "excess_median", "hv_ratio"}
        assert budget["floor"]["gd_plus"]["48"] == 0.0 and budget["floor"]["igd_plus"]["48"] > 0
        assert [(r["pop_size"], r["n_gen"]) for r in budget["population_sweep"]] == [(8, 6), (16, 3)]
        # The archive holds every population member: it reads at least as well in IGD+
        # (weakly Pareto compliant) at every budget.
        for pop, arc in zip(budget["as"], budget["as_archive"], strict=True):
            assert arc["evaluations"] == pop["evaluations"]
        for row in budget["population_sweep"]:
            assert row["archive"]["igd_plus"] <= row["population"]["igd_plus"] + 1e-12
        for point in budget["grid"] + budget["as"]:
            assert {"evaluations", "seeds", "median", "q25", "q75"} <= set(point)
        assert [p["evaluations"] for p in budget["grid"]] == [64, 100, 144]
        assert budget["as"][-1]["evaluations"] == 8 * 6 and budget["as"][-1]["seeds"] == 3
        # The grid front against the reference it seeded: never below it.
        assert case["table1_reference"]["grid"]["share_below"] == 0.0
        ref = (out / "fronts" / f"{f}_reference.csv").read_text().splitlines()
        assert ref[0] == "alpha_deg,beta_deg,omega_rad_s,power_W,speed_m_s" and len(ref) > 3
        speeds = [float(line.split(",")[4]) for line in ref[1:]]
        assert speeds == sorted(speeds)
        grid = (out / "grids" / f"{f}_grid_kinematic.csv").read_text().splitlines()
        assert len(grid) == 1 + 64 and grid[0].startswith("alpha_deg,beta_deg,omega_rad_s")
    assert {r["n_links"] for r in summary["robots"]["sliding"]} == {3, 6}
    for name in ("table1_reference.csv", "budget.csv", "omega_profile.csv", "robots.csv",
                 "figures/budget.png", "figures/reference_fronts.png", "figures/slope_local.png",
                 "fronts/sliding_as_archive_seed0.csv"):
        assert (out / name).exists(), name
    assert "The report's question" in (out / "report.md").read_text()


def test_second_run_reuses_every_stage(wiring_run, monkeypatch) -> None:
    out, first = wiring_run
    monkeypatch.setattr(grid_module, "evaluate_batches", _forbid)
    monkeypatch.setattr(reproduce_module, "evaluate", _forbid)
    monkeypatch.setattr(reproduce_module, "run_nsga2", _forbid)
    monkeypatch.setattr(reproduce_module, "parametrization_study", _forbid)
    again = reproduce(WIRING, out)
    assert all(t.cached for k, t in again.timings.items() if k not in ("analysis", "total"))
    # What the computation cost is still reported: the first run's machine figures.
    computed = again.summary["machine_when_computed"]
    assert computed == first.summary["machine_when_computed"]
    assert computed["wall_s"] == first.summary["machine"]["wall_s"]
    assert "grid sliding (kinematic)" in computed["stages"]
    assert again.summary["machine"]["wall_s"] < computed["wall_s"]
    assert "The last run that computed stages" in render_markdown(dict(again.summary))
    for method in ("PA", "AS"):
        for f, runs in _fronts(first, method).items():
            for (X1, F1), (X2, F2) in zip(runs, _fronts(again, method)[f], strict=True):
                np.testing.assert_array_equal(X1, X2)
                np.testing.assert_array_equal(F1, F2)


def test_reference_does_not_read_what_else_the_store_holds(wiring_run, tmp_path) -> None:
    """The store keeps every gait ever simulated under its settings (earlier attempts, other
    runs); the model's reference seeds from the run's own gaits, so a foreign gait in the
    store, even one that would dominate the whole front, changes nothing."""
    import shutil

    out, first = wiring_run
    shutil.copytree(out / "cache", tmp_path / "cache")
    for path in (tmp_path / "cache").glob("reference-*.json"):
        path.unlink()
    for path in (tmp_path / "cache").glob("evals-*.npz"):
        store = EvaluationStore(path, json.loads(path.with_suffix(".json").read_text())["settings"])
        store.add(np.array([[0.5, 1.0, 4.5]]), np.array([1e-3]), np.array([50.0]), np.array(["ok"]))
        store.save()
    again = reproduce(WIRING, tmp_path)
    assert not again.timings["reference sliding (kinematic)"].cached
    for f in WIRING.frictions:
        assert again.cases[f].as_simulated == first.cases[f].as_simulated
        a, b = first.references[f], again.references[f]
        for name in ("model", "kinematic"):
            np.testing.assert_array_equal(getattr(a, name).X, getattr(b, name).X)
            np.testing.assert_array_equal(getattr(a, name).power, getattr(b, name).power)
        assert (b.model.speed < 50.0).all()


def test_same_seed_gives_same_front_and_seeds_differ(wiring_run, tmp_path) -> None:
    _, first = wiring_run
    config = dataclasses.replace(WIRING, frictions=("sliding",), compare_backend=None,
                                 reference=NO_REFERENCE)
    fresh = reproduce(config, tmp_path)
    a, b = first.cases["sliding"], fresh.cases["sliding"]
    for r1, r2 in zip(a.pa + a.as_runs, b.pa + b.as_runs, strict=True):
        np.testing.assert_array_equal(r1.X, r2.X)
        np.testing.assert_array_equal(r1.front, r2.front)
    assert not np.array_equal(a.pa[0].X, a.pa[1].X)


def test_changed_setting_recomputes_only_its_stages(wiring_run, tmp_path, monkeypatch) -> None:
    config = dataclasses.replace(WIRING, frictions=("sliding",), compare_backend=None,
                                 reference=NO_REFERENCE)
    reproduce(config, tmp_path)
    counter = CountingEvaluate()
    monkeypatch.setattr(reproduce_module, "evaluate", counter)
    monkeypatch.setattr(grid_module, "evaluate_batches", _forbid)
    changed = reproduce(dataclasses.replace(config, pa_gen=7, as_gen=5), tmp_path)
    t = changed.timings
    assert t["grid sliding (kinematic)"].cached and t["study sliding"].cached
    assert not t["PA sliding seed 0"].cached and not t["AS sliding seed 0"].cached
    assert changed.cases["sliding"].pa[0].n_gen == 7
    # The AS store memoises the first 4 generations of each seed: only new gaits are run.
    assert 0 < counter.gaits <= 2 * 6


def test_interrupted_simulation_optimisation_resumes(tmp_path, monkeypatch) -> None:
    config = dataclasses.replace(WIRING, frictions=("sliding",), compare_backend=None,
                                 as_seeds=(0,), as_gen=5, reference=NO_REFERENCE)

    def interrupt_after_two(label: str, advance: int, total: int) -> None:
        if label == "AS sliding seed 0" and advance:
            interrupt_after_two.n += 1
            if interrupt_after_two.n == 2:
                raise KeyboardInterrupt

    interrupt_after_two.n = 0
    with pytest.raises(KeyboardInterrupt):
        reproduce(config, tmp_path, progress=interrupt_after_two)
    assert not list(tmp_path.glob("cache/as-*.json"))  # the stage did not finish
    counter = CountingEvaluate()
    monkeypatch.setattr(reproduce_module, "evaluate", counter)
    monkeypatch.setattr(grid_module, "evaluate_batches", _forbid)
    resumed = reproduce(config, tmp_path)
    assert counter.calls == 3 and counter.gaits <= 3 * 6  # generations 3-5 only
    monkeypatch.undo()
    reference = reproduce(config, tmp_path / "clean")
    np.testing.assert_array_equal(resumed.cases["sliding"].as_runs[0].X,
                                  reference.cases["sliding"].as_runs[0].X)


def test_as_sizes_from_study(tmp_path) -> None:
    config = dataclasses.replace(WIRING, frictions=("sliding",), compare_backend=None,
                                 pa_seeds=(0,), as_seeds=(0,), study_pop0=4, study_gen0=2,
                                 study_max_cycles=1, as_from_study=True,
                                 reference=NO_REFERENCE)
    result = reproduce(config, tmp_path)
    run = result.cases["sliding"].as_runs[0]
    assert (run.pop_size, run.n_gen, run.n_evaluations) == (4, 2, 8)
    assert result.summary["cases"]["sliding"]["as_settings"]["from_study"]


def test_simulation_objective_memoises_mujoco_results(tmp_path, monkeypatch) -> None:
    """The AS objective with the MuJoCo backend: values equal a direct batch, and persist."""
    short = Simulation(settle_time=0.1, min_cycles=1, max_cycles=1)
    config = ReproduceConfig(grid=TINY, backend="mujoco", ground="viscous", sim=short)
    settings = reproduce_module._eval_settings(config, "rolling")
    store = EvaluationStore(tmp_path / "evals.npz", settings)
    objective = simulation_objective(config, "rolling", store, nthread=1)
    X = np.array([[0.4, 1.0, 4.5], [0.3, 1.2, 5.0], [0.4, 1.0, 4.5]])
    power, speed = objective(X)
    direct = evaluate(X[:2], Robot(friction="rolling"), backend="mujoco", ground="viscous",
                      sim=short)
    np.testing.assert_allclose(power, direct.power[[0, 1, 0]], rtol=1e-12)
    np.testing.assert_allclose(speed, direct.speed[[0, 1, 0]], rtol=1e-12)
    assert len(store) == 2
    monkeypatch.setattr(reproduce_module, "evaluate", _forbid)
    reopened = EvaluationStore(tmp_path / "evals.npz", settings)
    p2, v2 = simulation_objective(config, "rolling", reopened)(X[::-1])
    np.testing.assert_array_equal(p2, power[::-1])
    other = EvaluationStore(tmp_path / "evals.npz", {**settings, "ground": "contact"})
    assert len(other) == 0  # a store of other settings is not reused


def test_quick_config_and_validation() -> None:
    quick = ReproduceConfig.quick_config()
    assert quick.quick and quick.grid.size == 100 and quick.compare_backend == "kinematic"
    assert ReproduceConfig().grid.size == 9000
    assert (ReproduceConfig().pa_pop, ReproduceConfig().pa_gen) == (100, 250)
    assert (ReproduceConfig().as_pop, ReproduceConfig().as_gen) == (48, 80)
    with pytest.raises(ParameterError):
        ReproduceConfig(backend="matlab")
    with pytest.raises(ParameterError):
        ReproduceConfig(as_seeds=())
    with pytest.raises(ParameterError):
        ReproduceConfig(frictions=("icy",))


def test_reproduce_command_is_registered(tmp_path) -> None:
    args = build_parser().parse_args(["reproduce", "--quick", "--out", str(tmp_path),
                                      "--ground", "viscous", "--seeds", "3", "--threads", "1"])
    from snakemj.cli import reproduce as command

    assert args.func is command.run and args.quick and args.seeds == 3
    default = build_parser().parse_args(["reproduce"])
    assert str(command.output_folder(default)) == "renders/paper" and default.ground == "contact"
    coulomb = build_parser().parse_args(["reproduce", "--ground", "coulomb"])
    assert str(command.output_folder(coulomb)) == "renders/paper-coulomb"


def test_budget_curve_holds_the_report_budget() -> None:
    """The NSGA-II budget curve samples the report's 3840 simulations exactly, whatever the
    run's length, so that "at 3840 simulations" reads that generation, not a neighbour."""
    from snakemj.pipeline.reference_summary import REPORT_BUDGET, _log_generations

    for n_gen in (160, 521):
        evaluations = [48 * (g + 1) for g in range(n_gen)]
        gens = _log_generations(evaluations)
        assert REPORT_BUDGET in [evaluations[g] for g in gens]
        assert gens[0] == 0 and gens[-1] == n_gen - 1 and np.all(np.diff(gens) > 0)
    short = [8 * (g + 1) for g in range(6)]  # never reaches the report's budget
    assert list(_log_generations(short)) == list(range(6))
    assert ReferenceSettings().budget_gen * ReferenceSettings().budget_pop == 25008
