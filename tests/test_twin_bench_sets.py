"""The video sets of ``bench/twin_generalisation.py``: the test and tuning sets that its figures and rules name."""

import importlib.util
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench" / "twin_generalisation.py"


def _bench():
    spec = importlib.util.spec_from_file_location("twin_generalisation", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_default_sets_are_the_22_test_and_12_tuning_videos():
    bench = _bench()
    test, tuning = bench.videos(), bench.videos(tuning=True)
    assert len(test) == 22 and len(tuning) == 12
    assert [v[0] for v in test[-2:]] == ["lookalike_9401", "lookalike_9402"]
    assert [v[0] for v in tuning[-2:]] == ["tune_lookalike_9511", "tune_lookalike_9512"]
    assert {v[2] for v in test}.isdisjoint({v[2] for v in tuning})  # no seed in both


def test_more_lookalike_videos_draw_further_seeds_and_keep_the_first_ones():
    bench = _bench()
    tuning = bench.videos(tuning=True, n_lookalikes=10)
    assert tuning[:12] == bench.videos(tuning=True)
    assert [v[2] for v in tuning[12 - 2:]] == list(range(9511, 9521))
    assert all(v[1] == "tune_lookalike" and not v[3] for v in tuning[10:])
    test = bench.videos(n_lookalikes=10)
    assert [v[0] for v in test[20:]] == [f"lookalike_{s}" for s in range(9401, 9411)]
    assert {v[2] for v in test}.isdisjoint({v[2] for v in tuning})
    assert len(bench.videos(n_lookalikes=0)) == 20


def test_a_negative_lookalike_count_is_refused_naming_it(tmp_path):
    bench = _bench()
    with pytest.raises(ValueError, match="must be >= 0; got -3"):
        bench.videos(n_lookalikes=-3)
    with pytest.raises(ValueError, match="got -1"):
        bench.main(["--lookalike-videos", "-1", "--out", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_more_photo_seeds_draw_further_seeds_of_each_setting_and_keep_the_first_ones(tmp_path):
    bench = _bench()
    tuning = bench.videos(tuning=True, n_photo_seeds=8)
    assert len(tuning) == 5 * 8 + 2
    assert set(bench.videos(tuning=True)) <= set(tuning)  # the 12 named by earlier rules stay as they were
    flat = [v for v in tuning if v[1] == "flat"]
    assert [v[2] for v in flat] == list(range(9501, 9509)) and all(v[3] for v in flat)
    assert bench.videos(n_photo_seeds=4) == bench.videos()
    assert {v[2] for v in bench.videos(n_photo_seeds=8)}.isdisjoint({v[2] for v in tuning})
    with pytest.raises(ValueError, match="seeds per setting on the photos must be >= 0; got -2"):
        bench.videos(n_photo_seeds=-2)
    with pytest.raises(ValueError, match="got -1"):
        bench.main(["--photo-seeds", "-1", "--out", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()
