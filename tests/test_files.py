"""snakemj.files: the atomic writer, the mode it gives files, strict JSON, output checks."""

import json
import math
import os
import stat

import numpy as np
import pytest

from snakemj import files
from snakemj.params import ParameterError


@pytest.mark.parametrize("umask", [0o022, 0o027, 0o077])
def test_written_files_get_the_umask_mode(tmp_path, umask):
    old = os.umask(umask)
    try:
        files.atomic_write_text(tmp_path / "a.txt", "x")
        files.atomic_savez(tmp_path / "b.npz", x=np.arange(3))
    finally:
        os.umask(old)
    for name in ("a.txt", "b.npz"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o666 & ~umask


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "r.csv"
    target.write_text("old")

    def fail(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", fail)
    with pytest.raises(OSError, match="No space"):
        files.atomic_write_text(target, "new")
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["r.csv"]


def test_strict_json_writes_null_for_nan_and_plain_numbers_for_numpy():
    text = files.dumps({"a": float("nan"), "b": np.float64(np.inf), "c": np.arange(2),
                        "d": (np.int64(3), -math.inf), "e": np.bool_(True)})
    assert json.loads(text) == {"a": None, "b": None, "c": [0, 1], "d": [3, None], "e": True}
    assert "NaN" not in text and "Infinity" not in text


def test_output_path_checks(tmp_path):
    assert files.check_output_path(tmp_path / "r.csv") == tmp_path / "r.csv"
    with pytest.raises(ParameterError, match="does not exist"):
        files.check_output_path(tmp_path / "no" / "r.csv")
    with pytest.raises(ParameterError, match="is a folder"):
        files.check_output_path(tmp_path)
    (tmp_path / "f").write_text("")
    with pytest.raises(ParameterError, match="is not a folder"):
        files.check_output_path(tmp_path / "f" / "r.csv")
    with pytest.raises(ParameterError, match=r"must end in \.csv"):
        files.check_output_path(tmp_path / "r.txt", suffixes=(".csv",))
    with pytest.raises(ParameterError, match="is not a folder"):
        files.check_output_folder(tmp_path / "f" / "out")
    assert files.check_output_folder(tmp_path / "new" / "out") == tmp_path / "new" / "out"
