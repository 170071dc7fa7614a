"""The pipeline on the coulomb ground: its reference front and the comparison with the viscous law."""

import dataclasses
import json

import numpy as np
import pytest

from snakemj.output.report import write_report
from snakemj.params import SearchSpace
from snakemj.pipeline.coulomb import optima
from snakemj.pipeline.reference_study import ReferenceSettings
from snakemj.pipeline.reproduce import ReproduceConfig, reproduce
from snakemj.study.grid import GridSpec
from snakemj.study.reference import RefineSettings

TINY = GridSpec(alpha_step_deg=29.0, beta_step_deg=58.0, omega_step=0.25,
                space=SearchSpace(omega=(4.25, 5.0)))  # 4 x 4 x 4, short periods
SMALL = RefineSettings(n_targets=3, maxiter=2, max_passes=2, fd_step=5e-3, ftol=2e-4,
                       ctol=3e-4, prefetch=True)
COULOMB = ReproduceConfig(
    grid=TINY, ground="coulomb", compare_backend=None, frictions=("sliding",), pa_seeds=(0,),
    pa_pop=12, pa_gen=6, study_pop0=6, study_gen0=4, study_max_cycles=2, as_seeds=(0,),
    as_pop=6, as_gen=2,
    reference=dataclasses.replace(ReferenceSettings.coulomb(quick=True), refine_model=SMALL,
                                  refine_kinematic=dataclasses.replace(SMALL, maxiter=10)),
)


@pytest.mark.slow
def test_dry_run_writes_the_comparison_with_the_viscous_law(tmp_path) -> None:
    """Several minutes: a 64-gait grid on MuJoCo's coulomb ground, its reference and the comparison."""
    result = reproduce(COULOMB, tmp_path)
    (f, coulomb), = result.coulomb.items()
    ref = result.references[f]
    assert ref.kinematic is None  # no perfect-tracking reference on the coulomb ground
    # The viscous optima were simulated on the Coulomb model: as many as the viscous searches.
    assert len(coulomb.viscous_on_coulomb[1]) == len(optima(coulomb.viscous)) == SMALL.n_targets + 1
    # The coulomb ground is much slower than the viscous law at the same gaits (weight 9.81 N per
    # link against c_n = 10 N s/m: friction of order 2 N at any slip speed).
    assert np.nanmax(coulomb.viscous_on_coulomb[2]) < coulomb.viscous.speed.max()
    write_report(result, tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    entry = summary["cases"][f]["coulomb"]
    assert {"viscous_reference", "top_speed", "shapes", "viscous_on_coulomb",
            "coulomb_on_viscous"} <= set(entry)
    assert "budget" not in summary["cases"][f] and summary["robots"] == {}
    assert summary["config"]["robot"]["mu_t"] == 0.11  # the Coulomb coefficients are recorded
    # Each ground's optima on the other ground need at least that ground's optimum power at
    # the speed they reach, up to how far the reference is from the true front: this one has
    # 3 targets and 2 iterations a pass (a gait came out 1.3 % below it when measured).
    for direction in ("viscous_on_coulomb", "coulomb_on_viscous"):
        assert entry[direction]["rows"]
        for row in entry[direction]["rows"]:
            assert row["excess_pct"] > -5.0
    md = (tmp_path / "report.md").read_text()
    assert "## Coulomb friction (beyond the report)" in md and "mu_t = 0.11" in md
    for name in ("coulomb.csv", "figures/coulomb_fronts.png", "figures/coulomb_gaits.png",
                 "figures/coulomb_waste.png", f"fronts/{f}_reference.csv"):
        assert (tmp_path / name).exists(), name
    assert not (tmp_path / f"fronts/{f}_reference_kinematic.csv").exists()
