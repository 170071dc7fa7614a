"""Writing files: one atomic writer for every file snakemj writes, and strict JSON.

Every result, table, figure, dataset and cache file goes through :func:`atomic_write_bytes`:
the bytes go to a temporary file in the target folder, are flushed to disk, and then
replace the target in one step, so a reader (or a resumed run) never sees half a file.
The file gets the mode an ordinary ``open()`` would give it (0666 less the umask), not
the 0600 of :func:`tempfile.mkstemp`.

JSON is written strictly (RFC 8259): NaN and infinities become ``null``, numpy scalars
and arrays become numbers and lists, tuples become lists.
"""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from snakemj.params import ParameterError


class OutputError(OSError):
    """A result could not be written; the message says where and why in one line."""


def current_umask() -> int:
    """The process's umask (read without changing it for longer than the call)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: a temporary file in the same folder, then replace.

    The folder is created if missing. The file's mode is 0666 less the umask.

    Raises:
        OSError: if the folder cannot be created or written, or the disk is full
            (the target is then left as it was).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """UTF-8 text version of :func:`atomic_write_bytes`."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_savez(path: str | os.PathLike, **arrays: np.ndarray) -> None:
    """:func:`numpy.savez` to ``path`` atomically (no pickled objects)."""
    buffer = io.BytesIO()
    np.savez(buffer, **{k: np.asarray(v) for k, v in arrays.items()})
    atomic_write_bytes(path, buffer.getvalue())


def jsonable(obj: object) -> object:
    """Mappings, sequences, arrays and numpy scalars as plain JSON-ready Python values.

    Keys become strings, tuples and arrays lists; floats are kept as they are (NaN too),
    so that settings hash the same before and after a round trip (see :func:`strict` for
    output files).
    """
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def strict(obj: object) -> object:
    """``obj`` with every value JSON can hold: NaN and infinities as None, numpy as Python.

    Mappings keep their keys (as strings); tuples, lists and arrays become lists.
    """
    if isinstance(obj, Mapping):
        return {str(k): strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [strict(v) for v in obj.tolist()]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dumps(obj: object, **options: object) -> str:
    """Strict JSON text of ``obj`` (see :func:`strict`); options go to :func:`json.dumps`.

    Raises:
        TypeError: for an object JSON cannot represent.
    """
    return json.dumps(strict(obj), allow_nan=False, **options)


def check_output_path(path: str | os.PathLike, *, suffixes: tuple[str, ...] = ()) -> Path:
    """Check, before any work, that a result can be written to ``path``.

    The folder must exist (or be creatable inside an existing writable folder) and be
    writable, and ``path`` must not be a folder. Nothing is created.

    Args:
        path: the file to write.
        suffixes: allowed file name endings (lower case, with the dot); empty allows any.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ParameterError: saying what is wrong with the path.
    """
    path = Path(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise ParameterError(f"{path}: the file name must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise ParameterError(f"{path} is a folder; give a file name")
    folder = path.parent
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if existing != folder:
        raise ParameterError(f"cannot write {path}: the folder {folder} does not exist")
    if not existing.is_dir():
        raise ParameterError(f"cannot write {path}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ParameterError(f"cannot write {path}: the folder {existing} is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        raise ParameterError(f"cannot write {path}: the file exists and is read-only")
    return path


def check_output_folder(folder: str | os.PathLike) -> Path:
    """Check, before any work, that files can be written under ``folder`` (created if missing).

    Raises:
        ParameterError: if ``folder`` is a file, or it or its nearest existing parent
            is not writable.
    """
    folder = Path(folder)
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ParameterError(f"cannot write into {folder}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ParameterError(f"cannot write into {folder}: {existing} is not writable")
    return folder
