"""Sharded sweeps from Python: `sweep(spec, shard=(i, n))` and `merge(dir)`
give the local sweep's table, byte for byte on disk; bad shards and
incomplete merges are ValueErrors naming what is wrong."""

import inspect
import os
import shutil

import numpy as np
import pytest

import massmuscle

SPEC = {"fibre": ["slow", "fast"], "activation": [0.2, 1.0], "scale": {"start": 1, "stop": 5, "step": 2}}


def read(path):
    with open(path, "rb") as f:
        return f.read()


@pytest.mark.parametrize("n", [1, 3, 20])
def test_shards_merge_into_the_local_table(tmp_path, n):
    local = massmuscle.sweep(SPEC, out=tmp_path / "local", jobs=2)
    rows = 0
    for i in range(n):
        part = massmuscle.sweep(SPEC, out=tmp_path / "sharded", jobs=1, shard=(i, n))
        rows += len(part["mass_kg"])
        assert (tmp_path / "sharded" / "shards" / f"{i}-of-{n}" / "shard.json").exists()
    assert rows == 12
    merged = massmuscle.merge(tmp_path / "sharded")
    assert read(tmp_path / "sharded" / "sweep.csv") == read(tmp_path / "local" / "sweep.csv")
    assert list(merged.keys()) == list(local.keys())
    for key in local:
        if local[key].dtype == object:
            assert list(merged[key]) == list(local[key]), key
        else:
            np.testing.assert_array_equal(merged[key], local[key], err_msg=key)


def test_a_shard_is_one_interleaved_share_of_the_points(tmp_path):
    part = massmuscle.sweep(SPEC, out=tmp_path / "s", shard=(1, 4))
    # Shard 1 of 4 of 12 points: points 1, 4 and 11 (the partition rotates
    # by one in each block of four).
    full = massmuscle.sweep(SPEC)
    np.testing.assert_array_equal(part["mass_kg"], full["mass_kg"][[1, 4, 11]])


def test_bad_shards_and_incomplete_merges_are_value_errors(tmp_path):
    for bad in [(2, 2), (-1, 2), (0, 0), "0/2", (1,)]:
        with pytest.raises(ValueError, match="shard"):
            massmuscle.sweep(SPEC, out=tmp_path / "bad", shard=bad)
    with pytest.raises(ValueError, match="out"):
        massmuscle.sweep(SPEC, shard=(0, 2))
    out = tmp_path / "s"
    massmuscle.sweep(SPEC, out=out, shard=(0, 3))
    massmuscle.sweep(SPEC, out=out, shard=(2, 3))
    with pytest.raises(ValueError, match=r"shard 1/3: no folder .*: all its 4 points are missing: 1, 3, 8, 10") as e:
        massmuscle.merge(out)
    assert "shard=(1, 3))" in str(e.value) and "--shard" not in str(e.value), str(e.value)
    assert not (out / "sweep.csv").exists(), "nothing is written for an incomplete merge"
    # Another spec's shard folder is refused.
    other = tmp_path / "other"
    massmuscle.sweep({"activation": [0.3, 0.4, 0.5]}, out=other, shard=(1, 3))
    with pytest.raises(ValueError, match="the shards differ: spec"):
        massmuscle.merge([out, other / "shards" / "1-of-3"], out=tmp_path / "m")
    with pytest.raises(FileNotFoundError, match="dirs"):
        massmuscle.merge(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="`dirs`"):
        massmuscle.merge(tmp_path / "empty")
    # Completing it makes the merge work.
    massmuscle.sweep(SPEC, out=out, shard=(1, 3))
    assert len(massmuscle.merge(os.fspath(out))["mass_kg"]) == 12
    shutil.rmtree(other)


def test_the_signatures_are_documented():
    sig = inspect.signature(massmuscle.sweep)
    assert sig.parameters["shard"].default is None
    assert "shard" in massmuscle.sweep.__doc__
    assert "ValueError" in massmuscle.merge.__doc__
    assert "merge" in massmuscle.__all__
