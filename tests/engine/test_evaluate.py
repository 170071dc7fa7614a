"""The Evaluation a call of evaluate returns, as a table (snakemj.engine.evaluate)."""

import csv
import io
import sys

import numpy as np
import pytest

from conftest import gait_array
from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluation import FIELD_COLUMNS, FIELDS, RESULT_COLUMNS, Evaluation
from snakemj.output.tables import evaluation_rows, format_rows


def _with_an_unstable_gait() -> Evaluation:
    """Two gaits scored by the perfect-tracking model, and a third whose numbers are NaN."""
    ok = evaluate(gait_array((30, 60, 2.0), (25, 70, 1.0)), backend="kinematic")
    nan = {f: np.full(1, np.nan) for f in FIELDS}
    failed = Evaluation(gaits=gait_array((10, 20, 0.5)), **nan, steady=np.zeros(1, bool),
                        status=np.array(["unstable"]), backend=ok.backend, ground=ok.ground)
    return Evaluation.concatenate([ok, failed])


def test_dataframe_columns_are_the_csv_header():
    result = _with_an_unstable_gait()
    header = next(csv.reader(io.StringIO(format_rows(evaluation_rows(result), RESULT_COLUMNS))))
    frame = result.to_dataframe()
    assert list(frame.columns) == header == list(RESULT_COLUMNS)
    assert frame.attrs == {"backend": result.backend, "ground": result.ground}


def test_dataframe_values_are_the_arrays():
    result = _with_an_unstable_gait()
    frame = result.to_dataframe()
    assert len(frame) == len(result) == 3
    for k, column in enumerate(("alpha_deg", "beta_deg")):
        np.testing.assert_array_equal(frame[column].to_numpy(), np.degrees(result.gaits[:, k]))
    np.testing.assert_array_equal(frame["omega_rad_s"].to_numpy(), result.gaits[:, 2])
    for field, column in FIELD_COLUMNS.items():
        np.testing.assert_array_equal(frame[column].to_numpy(), getattr(result, field))
    np.testing.assert_array_equal(frame["steady"].to_numpy(), result.steady)
    assert list(frame["status"]) == ["ok", "ok", "unstable"]


def test_dataframe_without_pandas_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now raises ImportError
    result = _with_an_unstable_gait()
    with pytest.raises(ImportError, match=r'pip install "snakemj\[pandas\]"'):
        result.to_dataframe()
