"""The bake cache trusts nothing it reads: an entry is used only when it is a regular
file whose checksum of key, shape and values matches and whose values are finite;
anything else is recomputed with a one-line warning, so the asset is byte for byte the
asset of a clean export."""

import os
import subprocess
import sys
import warnings
from datetime import timedelta

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from artprt.exporter.bake_cache import MAGIC, SUFFIX, BakeCache, CacheWarning, entry_digest
from artprt.exporter.export import ExportOptions, export
from artprt.exporter.frames import parse_clip_list
from artprt.samples.sample_character import SAMPLE_PATH

KEYS = ["a" * 64, "b" * 64]
SHAPE = (5, 4)


def stored(tmp_path):
    cache = BakeCache(tmp_path / "cache")
    values = np.arange(20, dtype=np.float32).reshape(SHAPE) / 7
    for key in KEYS:
        cache.store(key, values + (key == KEYS[1]))
    return cache, values


def refused(cache, key, shape=SHAPE):
    with pytest.warns(CacheWarning) as caught:
        assert cache.load(key, shape) is None
    (warning,) = caught
    message = str(warning.message)
    assert message.startswith(str(cache.folder / f"{key}{SUFFIX}")) and message.endswith("; recomputed")
    return message


def test_a_stored_entry_loads_exactly(tmp_path):
    cache, values = stored(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(cache.load(KEYS[0], SHAPE), values)
        assert cache.load("c" * 64, SHAPE) is None  # absent: no warning


def test_entries_rewritten_moved_or_forged_are_refused(tmp_path):
    cache, values = stored(tmp_path)
    first, second = (cache.folder / f"{k}{SUFFIX}" for k in KEYS)
    data = first.read_bytes()
    first.write_bytes(data[:-4] + np.float32(123.0).tobytes())  # same size, one value changed
    assert "checksum mismatch" in refused(cache, KEYS[0])
    first.write_bytes(second.read_bytes())  # another key's good entry
    assert "checksum mismatch" in refused(cache, KEYS[0])
    nan = values.copy()
    nan[2, 1] = np.nan  # a well-formed entry, checksum and all, of values no bake gives
    first.write_bytes(MAGIC + entry_digest(KEYS[0], nan) + nan.tobytes())
    assert "holds NaN or infinite values" in refused(cache, KEYS[0])
    assert "checksum mismatch" in refused(cache, KEYS[1], (4, 5))  # as many values, another shape
    second.write_bytes(second.read_bytes()[:50])
    assert f"holds 50 bytes, not a {len(MAGIC) + 32 + 80}-byte entry of shape (5, 4)" in refused(cache, KEYS[1])


def test_special_files_where_entries_belong_are_refused_and_replaced(tmp_path):
    cache, values = stored(tmp_path)
    first, second = (cache.folder / f"{k}{SUFFIX}" for k in KEYS)
    first.unlink()
    os.mkfifo(first)  # read, it would block the bake forever
    second.unlink()
    second.symlink_to("/dev/zero")
    assert "is not a regular file" in refused(cache, KEYS[0])
    assert "is not a regular file" in refused(cache, KEYS[1])
    cache.store(KEYS[0], values)
    cache.store(KEYS[1], values)
    assert first.is_file() and not second.is_symlink()
    np.testing.assert_array_equal(cache.load(KEYS[1], SHAPE), values)
    first.unlink()
    first.mkdir()  # a folder is not the cache's to delete: refused, and the frame goes unstored
    assert "is not a regular file" in refused(cache, KEYS[0])
    with pytest.warns(CacheWarning, match="is a folder; the frame is not stored"):
        cache.store(KEYS[0], values)
    assert first.is_dir()


@settings(max_examples=200, deadline=timedelta(seconds=2), suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(0, 200), flips=st.lists(st.integers(0, 8 * 200), max_size=4), tail=st.binary(max_size=8))
def test_any_change_to_an_entry_is_caught(tmp_path_factory, cut, flips, tail):
    folder = tmp_path_factory.mktemp("entries")
    cache, values = stored(folder)
    path = cache.folder / f"{KEYS[0]}{SUFFIX}"
    good = path.read_bytes()
    data = bytearray(good[:len(good) - cut] + tail)
    for bit in flips:
        if data:
            data[(bit // 8) % len(data)] ^= 1 << (bit % 8)
    path.write_bytes(bytes(data))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loaded = cache.load(KEYS[0], SHAPE)
    if bytes(data) == good:
        np.testing.assert_array_equal(loaded, values)
    else:
        assert loaded is None and len(caught) == 1 and issubclass(caught[0].category, CacheWarning)


# -- the export: a damaged cache changes nothing in the asset ------------------------------


OPTIONS = ExportOptions(train=parse_clip_list("wave@0:0.4,walk@0:0.2"), rays=16, pca=(2, 4), augment=0)


def test_an_export_through_a_damaged_cache_writes_the_clean_assets_bytes(tmp_path):
    clean = tmp_path / "clean.prt"
    export(SAMPLE_PATH, clean, OPTIONS, jobs=1, cache=None, progress=False)
    cache = BakeCache(tmp_path / "cache")
    export(SAMPLE_PATH, tmp_path / "first.prt", OPTIONS, jobs=1, cache=cache, progress=False)
    entries = sorted(cache.folder.iterdir())
    assert len(entries) >= 5
    values = np.frombuffer(entries[0].read_bytes()[len(MAGIC) + 32:], "<f4")
    entries[0].write_bytes(entries[0].read_bytes()[:-4] + np.float32(0.5).tobytes())  # rewritten
    entries[1].write_bytes(entries[2].read_bytes())  # moved from another key
    nan = values.copy()
    nan[7] = np.nan
    key = entries[3].name[:-len(SUFFIX)]
    entries[3].write_bytes(MAGIC + entry_digest(key, nan.reshape(-1, 16)) + nan.tobytes())  # forged, NaN
    entries[4].unlink()
    os.mkfifo(entries[4])
    with pytest.warns(CacheWarning) as caught:
        export(SAMPLE_PATH, tmp_path / "again.prt", OPTIONS, jobs=1, cache=cache, progress=False)
    assert len(caught) == 4, [str(w.message) for w in caught]
    assert (tmp_path / "again.prt").read_bytes() == clean.read_bytes()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # recomputed entries are sound again
        export(SAMPLE_PATH, tmp_path / "third.prt", OPTIONS, jobs=1, cache=cache, progress=False)
    assert (tmp_path / "third.prt").read_bytes() == clean.read_bytes()


def test_the_cli_warns_in_one_line_per_entry_and_succeeds(tmp_path):
    cache, output = tmp_path / "cache", tmp_path / "wave.npz"
    args = [sys.executable, "-m", "artprt", "bake", str(SAMPLE_PATH), "--clips", "wave@0:0.1", "--rays", "8",
            "--cache", str(cache), "-o", str(output)]
    subprocess.run(args, check=True, capture_output=True, timeout=300)
    entry = sorted(cache.iterdir())[0]
    entry.write_bytes(entry.read_bytes()[:-1] + b"\x00")
    result = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    warned = [line for line in result.stderr.splitlines() if line.startswith("artprt: warning:")]
    assert warned == [f"artprt: warning: {entry}: checksum mismatch: not the entry stored under this key; recomputed"]
    assert "Traceback" not in result.stderr
