"""A disk cache of the offline designs: their float arrays, keyed by a hash of their inputs.

The vehicle's servo pole placements (Eqs. 11-16, ``firmware_model/firmware/servo_design.py``),
the airframe's zero-order-hold discretisation, the estimator's periodic Kalman gains
(``estimator_design.py``), the GPS's geodetic fit and the station's relaxed shape targets
(``gcs/shape.py``) are pure functions of a few matrices and numbers, and each costs 0.1-0.5 s
per call (scipy's YT pole placement, the Riccati recursion, 28 000 field evaluations), against
a flight's loop of about 0.2 s. They are computed
once per machine and kept in the user's cache folder (``platformdirs.user_cache_dir``), or
``$FORMATION_HIL_CACHE_DIR`` when that is set:

- the key is a SHA-256 over a kind name, :data:`FORMAT`, every input array's dtype, shape and
  bytes, every input number's ``repr``, the versions of the libraries that compute the
  design (a new scipy may place the poles differently, and then the cache misses) and the
  source of the project's modules that compute it (:func:`source_digest`: an edited design
  misses too);
- a hit returns the very arrays the computation returned (``.npz`` stores float64 bits), so
  a flight with a warm cache is bit-identical to one without;
- each design is read once per process (a campaign's flights share it), and handed out as
  copies;
- a file that cannot be read (half-written, corrupt, from another format) is a miss, and a
  cache folder that cannot be written costs only the recomputation.

What the arrays mean stays with the caller; this module only stores them.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
import zipfile
from collections.abc import Callable, Mapping
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import numpy as np

CACHE_ENV = "FORMATION_HIL_CACHE_DIR"
APP_NAME = "formation-hil"
FORMAT = 1  # bump when a caller changes what it stores under the same inputs


def cache_dir() -> Path:
    """The folder of the cached designs: ``$FORMATION_HIL_CACHE_DIR``, else the user's cache."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir(APP_NAME)) / "designs"


@lru_cache(maxsize=64)
def library_versions(*names: str) -> tuple[str, ...]:
    """``name==version`` of each installed distribution (read from its metadata, not imported).
    Read once per process: parsing a distribution's metadata costs 1-2 ms, and every vehicle
    build asks for it (half of a warm campaign flight's set-up)."""
    out = []
    for name in names:
        try:
            out.append(f"{name}=={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            out.append(f"{name}==?")
    return tuple(out)


@lru_cache(maxsize=64)
def source_digest(*module_names: str) -> str:
    """SHA-256 (hex) of the source files of the named (imported) modules: part of a key, so
    that a design whose code was edited is computed again rather than read back."""
    h = hashlib.sha256()
    for name in module_names:
        h.update(Path(sys.modules[name].__file__ or "").read_bytes())
    return h.hexdigest()


def input_key(kind: str, parts: tuple) -> str:
    """SHA-256 (hex) of ``kind`` and the inputs: arrays by dtype, shape and bytes, the rest by repr."""
    h = hashlib.sha256(f"{kind}|{FORMAT}".encode())
    for part in parts:
        if isinstance(part, np.ndarray):
            a = np.ascontiguousarray(part)
            h.update(f"|array {a.dtype.str} {a.shape}|".encode())
            h.update(a.tobytes())
        else:
            h.update(f"|{part!r}".encode())
    return h.hexdigest()


def cached_arrays(
    kind: str, parts: tuple, compute: Callable[[], Mapping[str, np.ndarray]]
) -> dict[str, np.ndarray]:
    """The arrays ``compute()`` returns for these inputs, from the cache when it holds them."""
    path = cache_dir() / f"{kind}-{input_key(kind, parts)[:40]}.npz"
    stored = _memo.get(path)
    if stored is None:
        stored = _load(path)
        if stored is None:
            stored = {k: np.array(v) for k, v in compute().items()}
            _store(path, stored)
        _memo[path] = stored
    return {k: v.copy() for k, v in stored.items()}  # the caller may write into its arrays


_memo: dict[Path, dict[str, np.ndarray]] = {}  # this process's designs: a campaign reads each once


def _load(path: Path) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
        return None


def _store(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write atomically (a temporary file renamed into place): a reader sees all or nothing."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **arrays)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        pass  # a read-only or full cache folder: the design is simply recomputed next time
