"""Gait tables in and result tables out (CSV), for batches from the command line.

Input: a CSV file with a header holding the columns ``alpha,beta,omega``
(degrees, degrees, rad/s; other columns are ignored). Output: one row per input
row, in input order, with the results of :class:`~snakemj.evaluate.Evaluation`
and a ``status`` column (``ok``, ``not_steady``, ``unstable`` or
``invalid: <reason>``).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
import pathlib
import tempfile

import numpy as np

from snakemj.evaluate import FIELDS, Evaluation
from snakemj.params import Gait, ParameterError, SearchSpace

COLUMNS: tuple[str, ...] = ("alpha", "beta", "omega")
OUTPUT_COLUMNS: tuple[str, ...] = (
    ("line", "alpha_deg", "beta_deg", "omega") + FIELDS + ("steady", "status")
)


@dataclasses.dataclass(frozen=True)
class GaitTable:
    """The valid rows of a gait table and the reasons the others were refused."""

    gaits: np.ndarray  # (B, 3) alpha rad, beta rad, omega rad/s, valid rows only
    lines: np.ndarray  # (B,) file line number of each valid row
    raw: list[tuple[int, dict]]  # (line, row as read) for every data row, in order
    errors: dict[int, str]  # line -> reason, for the refused rows


def read_gait_table(path: pathlib.Path | str, *, space: SearchSpace = SearchSpace()) -> GaitTable:
    """Read ``alpha,beta,omega`` rows; a bad row is recorded with its line number, not raised.

    Raises:
        ParameterError: if the file cannot be read or lacks one of the columns.
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterError(f"cannot read gait table {path}: {exc.strerror}") from None
    reader = csv.DictReader(io.StringIO(text))
    header = [h.strip() for h in (reader.fieldnames or [])]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise ParameterError(
            f"{path}: the header must name the columns alpha,beta,omega (missing {', '.join(missing)})"
        )
    reader.fieldnames = header
    gaits, lines, raw, errors = [], [], [], {}
    for row in reader:
        line = reader.line_num
        raw.append((line, row))
        try:
            values = [float((row.get(c) or "").strip()) for c in COLUMNS]
            gait = Gait.from_degrees(*values)
            space.check(gait)
        except ValueError as exc:  # ParameterError is a ValueError
            reason = str(exc) if isinstance(exc, ParameterError) else "alpha, beta and omega must be numbers"
            errors[line] = reason
            continue
        gaits.append(gait.as_array())
        lines.append(line)
    arr = np.array(gaits).reshape(-1, 3)
    return GaitTable(gaits=arr, lines=np.array(lines, dtype=int), raw=raw, errors=errors)


def result_rows(table: GaitTable, result: Evaluation | None) -> list[dict]:
    """One output row per input row, in input order."""
    by_line = {}
    if result is not None:
        for i, line in enumerate(table.lines):
            by_line[int(line)] = result.record(i)
    rows = []
    for line, row in table.raw:
        if line in by_line:
            rec = by_line[line]
            out = {"line": line, **{k: rec.get(k) for k in OUTPUT_COLUMNS if k != "line"}}
        else:
            out = {k: None for k in OUTPUT_COLUMNS}
            out.update(line=line, alpha_deg=row.get("alpha"), beta_deg=row.get("beta"),
                       omega=row.get("omega"), status=f"invalid: {table.errors[line]}")
        rows.append(out)
    return rows


def write_rows(rows: list[dict], out: pathlib.Path | str | None, *, stream=None) -> None:
    """Write result rows as CSV to ``out`` atomically (temp file, then rename), or to ``stream``."""
    if out is None:
        writer = csv.DictWriter(stream, fieldnames=OUTPUT_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        return
    out = pathlib.Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=OUTPUT_COLUMNS, lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, out)
    except BaseException:
        pathlib.Path(tmp).unlink(missing_ok=True)
        raise
