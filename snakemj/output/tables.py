"""Gait tables in and result tables out (CSV): one column vocabulary for every file.

Every CSV snakemj reads or writes names its columns with their units:
``alpha_deg, beta_deg, omega_rad_s`` for a gait, then ``power_W, speed_m_s, ...``
(:data:`snakemj.engine.evaluation.RESULT_COLUMNS`). Input: a CSV with a header naming the three gait columns (the
older names ``alpha, beta, omega`` are accepted; other columns are ignored), so any
result, front or grid file can be fed back to ``snakemj evaluate --gaits``. A UTF-8
byte-order mark and CRLF line ends (a spreadsheet's CSV) are accepted. Output: one row per
input row, in input order, the input values echoed exactly as written, the results of
:class:`~snakemj.engine.evaluation.Evaluation` and a ``status`` column (``ok``, ``not_steady``,
``unstable`` or ``invalid: <reason>``). A missing value is an empty field, everywhere.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import pathlib
from collections.abc import Iterable, Sequence
from typing import TextIO

import numpy as np

from snakemj.engine.evaluation import (
    FIELD_COLUMNS,
    FIELDS,
    GAIT_COLUMNS,
    RESULT_COLUMNS,
    Evaluation,
)
from snakemj.files import atomic_write_text
from snakemj.params import Gait, ParameterError, SearchSpace
from snakemj.physics.families import GaitFamily
from snakemj.study.grid import GridData

LEGACY_GAIT_COLUMNS: dict[str, str] = {"alpha": "alpha_deg", "beta": "beta_deg",
                                       "omega": "omega_rad_s"}
OUTPUT_COLUMNS: tuple[str, ...] = ("line",) + RESULT_COLUMNS
MISSING = ""  # how every CSV writes a missing value (NaN, unstable, refused)


@dataclasses.dataclass(frozen=True)
class GaitTable:
    """The valid rows of a gait table and the reasons the others were refused."""

    gaits: np.ndarray  # (B, 3) alpha rad, beta rad, omega rad/s, valid rows only
    lines: np.ndarray  # (B,) file line number of each valid row
    raw: list[tuple[int, dict]]  # (line, {gait column: text as written}) per data row
    errors: dict[int, str]  # line -> reason, for the refused rows


def _gait_header(path: pathlib.Path, header: Sequence[str]) -> dict[str, str]:
    """Map each gait column to the header name that holds it (new names first)."""
    names = {h.strip().lower(): h for h in header}
    found = {}
    for column in GAIT_COLUMNS:
        legacy = next(k for k, v in LEGACY_GAIT_COLUMNS.items() if v == column)
        for name in (column, legacy):
            if name in names:
                found[column] = names[name]
                break
    missing = [c for c in GAIT_COLUMNS if c not in found]
    if missing:
        raise ParameterError(
            f"{path}: the header must name the columns {','.join(GAIT_COLUMNS)} (or "
            f"alpha,beta,omega); missing {', '.join(missing)}"
        )
    return found


def read_gait_table(path: pathlib.Path | str, *, space: SearchSpace = SearchSpace()) -> GaitTable:
    """Read the gait rows of a CSV; a bad row is recorded with its line number, not raised.

    Raises:
        ParameterError: if the file cannot be read, is not UTF-8 text, or lacks a gait column.
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # -sig: drops a spreadsheet's BOM
    except OSError as exc:
        raise ParameterError(f"cannot read gait table {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ParameterError(f"{path} is not UTF-8 text; save it as CSV (UTF-8)") from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    columns = _gait_header(path, reader.fieldnames or [])
    gaits, lines, raw, errors = [], [], [], {}
    for row in reader:
        line = reader.line_num
        texts = {c: (row.get(columns[c]) or "").strip() for c in GAIT_COLUMNS}
        raw.append((line, texts))
        try:
            gait = Gait.from_degrees(*(float(texts[c]) for c in GAIT_COLUMNS))
            space.check(gait)
        except ValueError as exc:  # ParameterError is a ValueError
            errors[line] = (str(exc) if isinstance(exc, ParameterError)
                            else "alpha, beta and omega must be numbers")
            continue
        gaits.append(gait.as_array())
        lines.append(line)
    arr = np.array(gaits).reshape(-1, 3)
    return GaitTable(gaits=arr, lines=np.array(lines, dtype=int), raw=raw, errors=errors)


def read_family_table(path: pathlib.Path | str, fam: GaitFamily) -> GaitTable:
    """Read the gait rows of a CSV of a gait family's parameters (its :attr:`~GaitFamily.columns`).

    Angles are in degrees (``*_deg`` columns), omega in rad/s, the taper dimensionless;
    rows outside the family's bounds are refused with their line, as in
    :func:`read_gait_table`.

    Raises:
        ParameterError: if the file cannot be read or lacks one of the family's columns.
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ParameterError(f"cannot read gait table {path}: {exc.strerror}") from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    names = {h.strip().lower(): h for h in reader.fieldnames or []}
    missing = [c for c in fam.columns if c.lower() not in names]
    if missing:
        raise ParameterError(f"{path}: a {fam.name} gait table names the columns "
                             f"{','.join(fam.columns)}; missing {', '.join(missing)}")
    scale = fam.to_degrees(np.ones(fam.n_var))
    params, lines, raw, errors = [], [], [], {}
    for row in reader:
        line = reader.line_num
        texts = {c: (row.get(names[c.lower()]) or "").strip() for c in fam.columns}
        raw.append((line, texts))
        try:
            values = np.array([float(texts[c]) for c in fam.columns]) / scale
            fam.check(values)
            check_bounds(fam, values)
        except ValueError as exc:
            errors[line] = (str(exc) if isinstance(exc, ParameterError)
                            else f"{', '.join(fam.columns)} must be numbers")
            continue
        params.append(values)
        lines.append(line)
    arr = np.array(params).reshape(-1, fam.n_var)
    return GaitTable(gaits=arr, lines=np.array(lines, dtype=int), raw=raw, errors=errors)


def check_bounds(fam: GaitFamily, values: np.ndarray) -> None:
    """Raise ParameterError if a parameter vector (P,) lies outside the family's bounds.

    Raises:
        ParameterError: naming the parameter, its value and the allowed range, in the
            units of the family's columns.
    """
    scale = fam.to_degrees(np.ones(fam.n_var))
    for i in np.flatnonzero((values < fam.lower - 1e-9) | (values > fam.upper + 1e-9)):
        raise ParameterError(f"{fam.columns[i]} = {values[i] * scale[i]:g} is outside "
                             f"[{fam.lower[i] * scale[i]:g}, {fam.upper[i] * scale[i]:g}]")


def output_columns(result: Evaluation | None, fam: GaitFamily | None = None) -> tuple[str, ...]:
    """The columns of a result table: ``line``, the gait's parameters, the results."""
    gait = fam.columns if fam is not None else (
        result.param_columns if result is not None else GAIT_COLUMNS)
    return ("line",) + tuple(gait) + RESULT_COLUMNS[len(GAIT_COLUMNS):]


def _cell(value: object) -> object:
    """A CSV cell: floats in full precision (repr), NaN and None as :data:`MISSING`."""
    if value is None:
        return MISSING
    if isinstance(value, (float, np.floating)):
        return repr(float(value)) if math.isfinite(value) else MISSING
    return value


def evaluation_rows(result: Evaluation) -> list[dict]:
    """One row of :data:`RESULT_COLUMNS` per gait of ``result`` (gait in deg, deg, rad/s)."""
    rows = []
    params = result._param_values()
    for i in range(len(result)):
        row = {column: float(values[i]) for column, values in params.items()}
        row.update({FIELD_COLUMNS[f]: float(getattr(result, f)[i]) for f in FIELDS})
        row.update(steady=bool(result.steady[i]), status=str(result.status[i]))
        rows.append(row)
    return rows


def result_rows(table: GaitTable, result: Evaluation | None) -> list[dict]:
    """One row of :data:`OUTPUT_COLUMNS` per input row, in input order, inputs echoed as written."""
    by_line = {}
    if result is not None:
        for line, row in zip(table.lines, evaluation_rows(result), strict=True):
            by_line[int(line)] = row
    rows = []
    for line, texts in table.raw:
        out = {k: None for k in OUTPUT_COLUMNS}
        out.update({k: None for k in texts})
        if line in by_line:
            out.update(by_line[line])
        else:
            out["status"] = f"invalid: {table.errors[line]}"
        out.update(line=line, **texts)
        rows.append(out)
    return rows


def format_rows(rows: Iterable[dict], columns: Sequence[str] = OUTPUT_COLUMNS) -> str:
    """CSV text (LF line ends) of ``rows`` with ``columns``; missing values empty."""
    buffer = io.StringIO()
    write_csv(buffer, rows, columns)
    return buffer.getvalue()


def write_csv(stream: TextIO, rows: Iterable[dict], columns: Sequence[str]) -> None:
    """Write a header and ``rows`` to ``stream`` in the table vocabulary."""
    writer = csv.DictWriter(stream, fieldnames=list(columns), lineterminator="\n",
                            extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(row.get(k)) for k in columns})


def write_rows(rows: list[dict], out: pathlib.Path | str | None, *,
               stream: TextIO | None = None,
               columns: Sequence[str] = OUTPUT_COLUMNS) -> None:
    """Write result rows as CSV to ``out`` atomically, or to ``stream`` when ``out`` is None.

    Raises:
        OSError: if ``out`` cannot be written (the rows are then not written anywhere).
    """
    if out is None:
        write_csv(stream, rows, columns)
        return
    atomic_write_text(out, format_rows(rows, columns))


def grid_rows(data: GridData) -> list[dict]:
    """Rows of :data:`RESULT_COLUMNS` for every node of a grid, in the C order of its arrays.

    The gait columns are the grid's own nodes in degrees (``lo + k * step``), not values
    converted back from radians. Nodes not evaluated yet have status ``pending``.
    """
    A, B, W = np.meshgrid(*data.spec.axes_deg, indexing="ij")
    flat = {f: np.asarray(data.fields[f]).reshape(-1) for f in FIELDS}
    status = np.asarray(data.status).reshape(-1)
    rows = []
    for i, (a, b, w) in enumerate(zip(A.ravel(), B.ravel(), W.ravel(), strict=True)):
        row = {"alpha_deg": float(a), "beta_deg": float(b), "omega_rad_s": float(w)}
        row.update({FIELD_COLUMNS[f]: float(flat[f][i]) for f in FIELDS})
        row.update(steady=str(status[i]) == "ok", status=str(status[i]))
        rows.append(row)
    return rows


def write_grid_csv(data: GridData, out: pathlib.Path | str) -> pathlib.Path:
    """Write every node of a grid as CSV (:data:`RESULT_COLUMNS`), atomically.

    Raises:
        OSError: if ``out`` cannot be written.
    """
    atomic_write_text(out, format_rows(grid_rows(data), RESULT_COLUMNS))
    return pathlib.Path(out)
