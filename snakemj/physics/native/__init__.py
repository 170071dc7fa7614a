"""Compiled kernels, built on first use with the system C compiler and loaded by ctypes.

Four kernels, each the twin of a numpy function that stays as the fallback and the
reference of the tests:

* :func:`orbit_cycle`, the orbit solver's RK4 cycle, whose numpy form spends ~90 % of
  the warm start in Python overhead (a few numpy calls per RK4 stage on arrays of a few
  numbers per gait); it does the same operations in the same order, per gait;
* :func:`orbit_newton`, the Newton shooting around that cycle, per gait (numpy pays a
  few fancy-indexed copies of the whole batch per iteration);
* :func:`kinematic_affine` and :func:`kinematic_rhs`, the perfect-tracking model of
  eq. 4 row by row (its coefficients and its measurement), which numpy builds from
  (B, n, n) temporaries; they take cos and sin of theta_i - theta_j from the links'
  own sines and cosines, so they differ from numpy in the last bits. With a ``law``,
  :func:`kinematic_rhs` is the Coulomb ground's perfect-tracking model
  (:func:`snakemj.physics.coulomb.kinematic_rhs`).

All release the GIL, so that warm starts run beside the MuJoCo rollout threads instead
of taking turns with them.

The shared library is cached under ``$SNAKEMJ_CACHE_DIR`` (default
``~/.cache/snakemj``, or the temporary folder if the home is read-only), named by a hash of the source, the flags and the
platform, and written atomically (a Dask worker compiling at the same time
cannot load a half-written file). Without a compiler, or with ``SNAKEMJ_NATIVE=0``,
:func:`orbit_cycle` returns None and callers use numpy, with one warning.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

SOURCES = tuple(Path(__file__).with_name(name) for name in ("orbit_cycle.c", "kinematic.c"))
# No FMA contraction: the kernel rounds as numpy does, product by product.
MAX_LINKS = 64  # NMAX of kinematic.c: longer chains use numpy
CFLAGS = ("-O3", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")


class NativeUnavailable(RuntimeError):
    """The kernel could not be built or loaded; the message says why."""


def cache_dir() -> Path:
    """Folder of the compiled kernels: ``$SNAKEMJ_CACHE_DIR`` or ``~/.cache/snakemj``."""
    root = os.environ.get("SNAKEMJ_CACHE_DIR")
    return Path(root) if root else Path.home() / ".cache" / "snakemj"


def enabled() -> bool:
    """False when ``SNAKEMJ_NATIVE=0`` asks for the numpy kernels."""
    return os.environ.get("SNAKEMJ_NATIVE", "1").strip() not in ("0", "false", "no", "off")


def _compiler() -> str:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    raise NativeUnavailable("no C compiler found (set CC, or install gcc)")


def build() -> Path:
    """Compile the kernel if its cached library is missing; return the library's path.

    Raises:
        NativeUnavailable: no compiler, or the compiler failed (its stderr is in the message).
    """
    source = b"".join(path.read_bytes() for path in SOURCES)
    tag = hashlib.sha256(
        source + " ".join(CFLAGS).encode() + sys.platform.encode() + platform.machine().encode()
    ).hexdigest()[:16]
    name = f"kernels-{tag}.so"
    folders = [cache_dir()]
    if "SNAKEMJ_CACHE_DIR" not in os.environ and hasattr(os, "getuid"):  # read-only home
        folders.append(Path(tempfile.gettempdir()) / f"snakemj-{os.getuid()}")
    for folder in folders:
        if (folder / name).exists() and _private(folder, folder is not folders[0]):
            return folder / name
    cc = _compiler()
    for folder in folders:
        try:
            folder.mkdir(mode=0o700, parents=True, exist_ok=True)
            if not _private(folder, folder is not folders[0]):
                raise OSError(f"{folder} is not ours alone")
            fd, tmp = tempfile.mkstemp(dir=folder, suffix=".so.tmp")
            break
        except OSError as err:
            reason = err
    else:
        raise NativeUnavailable(f"no writable cache folder ({reason})")
    lib = folder / name
    os.close(fd)
    try:
        done = subprocess.run([cc, *CFLAGS, "-o", tmp, *map(str, SOURCES), "-lm"],
                              capture_output=True, text=True, timeout=120)
        if done.returncode:
            names = ", ".join(path.name for path in SOURCES)
            raise NativeUnavailable(f"{cc} failed on {names}: {done.stderr.strip()}")
        os.replace(tmp, lib)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return lib


def _private(folder: Path, shared_parent: bool) -> bool:
    """True unless ``folder`` sits in a shared temporary folder and another user could write it."""
    if not shared_parent:
        return True
    st = folder.stat()
    return st.st_uid == os.getuid() and not st.st_mode & 0o022


@functools.lru_cache(maxsize=1)
def _library():
    if not enabled():
        return None
    try:
        lib = ctypes.CDLL(str(build()))  # CDLL: calls release the GIL
    except (NativeUnavailable, OSError, subprocess.SubprocessError) as err:
        warnings.warn(f"snakemj: compiled kernels unavailable ({err}); using numpy, "
                      "about 20x slower warm starts and 7-11x slower perfect tracking",
                      RuntimeWarning, stacklevel=3)
        return None
    ptr = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
    size = ctypes.c_long
    lib.orbit_cycle.argtypes = [size, size] + [ptr] * 7
    lib.orbit_cycle.restype = None
    real = ctypes.c_double
    lib.orbit_newton.argtypes = [size, size, ptr, ptr, ptr, real, real, size, ptr, ptr, ptr, ptr]
    lib.orbit_newton.restype = None
    lib.kinematic_affine.argtypes = [size, size] + [ptr] * 10
    lib.kinematic_affine.restype = ctypes.c_int
    lib.kinematic_rhs.argtypes = [size, size] + [ptr] * 13
    lib.kinematic_rhs.restype = ctypes.c_int
    # Raw addresses (checked by _address): the Coulomb model calls it four times per RK4
    # step on a few numbers per gait, where ndpointer's checks would cost more than the rows.
    lib.coulomb_kinematic_rhs.argtypes = [size, size] + [ctypes.c_void_p] * 14
    lib.coulomb_kinematic_rhs.restype = ctypes.c_int
    return lib


_numpy_forced = [0]  # open numpy_kernels() blocks


@contextlib.contextmanager
def numpy_kernels() -> Iterator[None]:
    """Every kernel in its numpy form while the block runs, in every thread of the process.

    For measuring one form against the other; :func:`kernel_form` says ``"numpy"`` inside
    the block, so that results computed there are keyed as the numpy form's.
    """
    _numpy_forced[0] += 1
    try:
        yield
    finally:
        _numpy_forced[0] -= 1


def _kernels():
    """The loaded library, or None where the numpy form is asked for or nothing loads."""
    return None if _numpy_forced[0] else _library()


def available() -> bool:
    """True when the compiled kernels are in use (built, loaded and not disabled)."""
    return _kernels() is not None


def kernel_form() -> str:
    """The form of the kernels this process uses: ``"compiled"`` or ``"numpy"``.

    The two differ in the last bits (about 1e-14 relative), so results record the form
    and cache keys tell them apart. Asking builds the compiled kernels if they are missing.
    """
    return "compiled" if available() else "numpy"


def _stage_grid(name: str, A, b, xi0, h) -> tuple[np.ndarray, ...]:
    """A, b, xi0, h as C-contiguous float64, checked against each other's shapes."""
    A, b, xi0, h = (np.ascontiguousarray(a, dtype=np.float64) for a in (A, b, xi0, h))
    B, stages = A.shape[0], A.shape[1]
    if A.shape != (B, stages, 3, 3) or b.shape != (B, stages, 3) or xi0.shape != (B, 3) \
            or h.shape != (B,):
        raise ValueError(f"{name}: inconsistent shapes {A.shape}, {b.shape}, {xi0.shape}, "
                         f"{h.shape}")
    return A, b, xi0, h


def orbit_cycle(A: np.ndarray, b: np.ndarray, xi0: np.ndarray, h: np.ndarray):
    """Compiled :func:`snakemj.physics.orbit._cycle_numpy`; None when the kernel is unavailable.

    Args:
        A: (B, 2S+1, 3, 3), b: (B, 2S+1, 3) the stage grid; xi0: (B, 3); h: (B,) s.

    Returns:
        xi(T) (B, 3), the monodromy matrix (B, 3, 3) and xi at every step (B, S+1, 3).
    """
    lib = _kernels()
    if lib is None:
        return None
    A, b, xi0, h = _stage_grid("orbit_cycle", A, b, xi0, h)
    B, S = len(A), (A.shape[1] - 1) // 2
    xT = np.empty((B, 3))
    Phi = np.empty((B, 3, 3))
    xis = np.empty((B, S + 1, 3))
    if B:
        lib.orbit_cycle(B, S, A, b, xi0, h, xT, Phi, xis)
    return xT, Phi, xis


def orbit_newton(A: np.ndarray, b: np.ndarray, xi0: np.ndarray, h: np.ndarray, *, tol: float,
                 light_below: float, iterations: int):
    """Compiled :func:`snakemj.physics.orbit._newton_numpy`; None when the kernel is unavailable.

    Args:
        A, b, xi0, h: as for :func:`orbit_cycle`. tol, light_below, iterations: see
            :func:`snakemj.physics.orbit._newton_numpy`.

    Returns:
        xi(0) (B, 3), residual (B,), xi at every step of the last cycle (B, S+1, 3), and
        the full and light cycles run (B, 2).
    """
    lib = _kernels()
    if lib is None:
        return None
    A, b, x, h = _stage_grid("orbit_newton", A, b, xi0, h)
    x = x.copy()  # the kernel writes it
    B, S = len(A), (A.shape[1] - 1) // 2
    res, xis, cycles = np.empty(B), np.empty((B, S + 1, 3)), np.empty((B, 2))
    if B:
        lib.orbit_newton(B, S, A, b, h, float(tol), float(light_below), int(iterations), x, res,
                         xis, cycles)
    return x, res, xis, cycles


def _rows(shape, n: int) -> tuple[np.ndarray, ...]:
    arrays = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in shape)
    R = len(arrays[0])
    if any(a.shape != (R, n - 1) for a in arrays):
        raise ValueError(f"shape rows must be ({R}, {n - 1}), got {[a.shape for a in arrays]}")
    return arrays


def _chain_args(chain, constants) -> list[np.ndarray]:
    """T, N, H, (D D')^-1 D and the constants (link inertia, c_t, c_n, c_rot, total mass)."""
    key = (id(chain), tuple(float(c) for c in constants))
    found = _CHAIN_ARGS.get(key)
    if found is None or found[0] is not chain:
        matrices = [np.ascontiguousarray(m, dtype=np.float64)
                    for m in (chain.T, chain.N, chain.H, chain.DDt_inv_D)]
        found = (chain, matrices + [np.array(key[1], dtype=np.float64)])
        if len(_CHAIN_ARGS) >= 64:
            _CHAIN_ARGS.clear()
        _CHAIN_ARGS[key] = found  # holds the chain, so that its id is not reused meanwhile
    return found[1]


_CHAIN_ARGS: dict[tuple, tuple] = {}  # (id(chain), constants) -> (chain, the kernel's arrays)


def kinematic_affine(shape, chain, constants):
    """Compiled :func:`snakemj.physics.analytic.kinematic_affine`; None when unavailable.

    Args:
        shape: (phi, phi', phi''), each (R, n-1). chain: the robot's
            :class:`~snakemj.physics.analytic.ChainMatrices`. constants: link inertia
            kg m^2, c_t and c_n N s/m, c_rot N m s, total mass kg.

    Returns:
        b (R, 3) and A (R, 3, 3).
    """
    lib, n = _kernels(), chain.H.shape[0]
    if lib is None or n > MAX_LINKS:
        return None
    rows = _rows(shape, n)
    R = len(rows[0])
    b, A = np.empty((R, 3)), np.empty((R, 3, 3))
    if R and lib.kinematic_affine(R, n, *rows, *_chain_args(chain, constants), b, A):
        raise ValueError(f"kinematic_affine: bad chain of {n} links")
    return b, A


def kinematic_rhs(z, shape, chain, constants, law=None):
    """Compiled :func:`snakemj.physics.analytic.kinematic_rhs` with a given shape; None when unavailable.

    With ``law`` = (mu_t, mu_n, mu_r m, normal force N, mu_max v_reg m/s), the compiled
    :func:`snakemj.physics.coulomb.kinematic_rhs` (law C_reg; the constants' c_t, c_n
    and c_rot are not read).

    Args:
        z: (R, 6) reduced state. shape, chain, constants: as for :func:`kinematic_affine`.
        law: None for the viscous law, else law C_reg's coefficients as above.

    Returns:
        z' (R, 6), input power (R,) W, dissipated power (R,) W, joint torques (R, n-1) N m.
    """
    lib, n = _kernels(), chain.H.shape[0]
    if lib is None or n > MAX_LINKS:
        return None
    rows = _rows(shape, n)
    R = len(rows[0])
    z = np.ascontiguousarray(z, dtype=np.float64)
    if z.shape != (R, 6):
        raise ValueError(f"kinematic_rhs: z must be ({R}, 6), got {z.shape}")
    z_dot, power, dissipated, torque = np.empty((R, 6)), np.empty(R), np.empty(R), np.empty((R, n - 1))
    if law is not None:
        arrays = (z, *rows, *_chain_args(chain, constants),
                  np.ascontiguousarray(law, dtype=np.float64).reshape(5),
                  z_dot, power, dissipated, torque)
        if R and lib.coulomb_kinematic_rhs(R, n, *map(_address, arrays)):
            raise ValueError(f"kinematic_rhs: bad chain of {n} links")
    elif R and lib.kinematic_rhs(R, n, z, *rows, *_chain_args(chain, constants), z_dot, power,
                                 dissipated, torque):
        raise ValueError(f"kinematic_rhs: bad chain of {n} links")
    return z_dot, power, dissipated, torque


def _address(a: np.ndarray) -> int:
    """The data address of a C-contiguous float64 array (which the caller keeps alive)."""
    if a.dtype != np.float64 or not a.flags.c_contiguous:
        raise ValueError("a compiled kernel takes C-contiguous float64 arrays")
    return a.__array_interface__["data"][0]
