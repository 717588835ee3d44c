"""link/design_cache.py: a hit returns the computed arrays bit for bit, the key covers every
input, a corrupt file is a miss, and an unwritable folder only costs the recomputation."""

from __future__ import annotations

import numpy as np
import pytest

from link import design_cache
from link.design_cache import cached_arrays, input_key


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(design_cache.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(design_cache, "_memo", {})
    return tmp_path


def _counting(values):
    calls = []

    def compute():
        calls.append(1)
        return {"x": np.array(values, dtype=float)}

    return compute, calls


def test_hit_returns_the_stored_bits_and_does_not_recompute(cache, monkeypatch):
    compute, calls = _counting([0.1, 1.0 / 3.0, np.nextafter(1.0, 2.0)])
    first = cached_arrays("t", (np.eye(2), 3.0), compute)
    monkeypatch.setattr(design_cache, "_memo", {})  # a new process: read from disk
    second = cached_arrays("t", (np.eye(2), 3.0), compute)
    assert calls == [1]
    assert first["x"].tobytes() == second["x"].tobytes()
    assert len(list(cache.glob("t-*.npz"))) == 1


def test_the_caller_gets_copies(cache):
    compute, _ = _counting([1.0, 2.0])
    a = cached_arrays("t", (1,), compute)
    a["x"][0] = 99.0
    assert cached_arrays("t", (1,), compute)["x"][0] == 1.0


@pytest.mark.parametrize(
    "other",
    [
        (np.eye(2) * (1 + 1e-16 * 4), 3.0),  # one bit of one element
        (np.eye(2).astype(np.float32), 3.0),  # dtype
        (np.eye(4).reshape(2, 8)[:, :4].copy(), 3.0),  # another array of the same size
        (np.eye(2), 3.0000000000000004),  # a number's last bit
        (np.eye(2), 3),  # int against float
    ],
)
def test_key_covers_every_input(other):
    assert input_key("t", (np.eye(2), 3.0)) != input_key("t", other)
    assert input_key("t", (np.eye(2), 3.0)) != input_key("u", (np.eye(2), 3.0))


def test_corrupt_file_is_a_miss(cache, monkeypatch):
    compute, calls = _counting([2.0])
    cached_arrays("t", (5,), compute)
    (path,) = cache.glob("t-*.npz")
    path.write_bytes(b"not a zip file")
    monkeypatch.setattr(design_cache, "_memo", {})
    assert cached_arrays("t", (5,), compute)["x"].tolist() == [2.0]
    assert calls == [1, 1]
    monkeypatch.setattr(design_cache, "_memo", {})
    cached_arrays("t", (5,), compute)  # rewritten whole: a hit again
    assert calls == [1, 1]


def test_unwritable_cache_folder_recomputes(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv(design_cache.CACHE_ENV, str(blocker / "designs"))  # a folder under a file
    monkeypatch.setattr(design_cache, "_memo", {})
    compute, calls = _counting([4.0])
    assert cached_arrays("t", (1,), compute)["x"].tolist() == [4.0]
    monkeypatch.setattr(design_cache, "_memo", {})
    assert cached_arrays("t", (1,), compute)["x"].tolist() == [4.0]
    assert calls == [1, 1]


def test_default_folder_is_the_users_cache(monkeypatch):
    import platformdirs

    monkeypatch.delenv(design_cache.CACHE_ENV, raising=False)
    assert design_cache.cache_dir() == (
        design_cache.Path(platformdirs.user_cache_dir(design_cache.APP_NAME)) / "designs"
    )
