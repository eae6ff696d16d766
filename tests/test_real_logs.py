"""Real current logs: the UR3 CobotOps file as published, and a user's own CSV / NPZ / Parquet."""

from __future__ import annotations

import shutil
import warnings

import numpy as np
import pandas as pd
import pytest

from predictors.datasets import (
    UR3_CREDIT,
    CurrentDataset,
    DroppedRowsWarning,
    load_current_log,
    load_ur3_cobotops,
    make_windows,
)
from predictors.datasets import ur3 as ur3_log


def _ur3_path():
    try:
        return ur3_log.find_ur3_file()
    except FileNotFoundError:
        return None


UR3 = _ur3_path()
needs_ur3 = pytest.mark.skipif(UR3 is None, reason="UR3 CobotOps file not available")


@pytest.fixture(scope="module")
def ur3() -> CurrentDataset:
    with pytest.warns(DroppedRowsWarning, match="dropped 54 of 7409 rows"):
        return load_ur3_cobotops()


# ------------------------------------------------------------------------------ UR3
@needs_ur3
def test_ur3_rows_and_dropped_count(ur3):
    assert len(ur3) + ur3.meta["dropped_rows"] == 7409
    assert ur3.meta["dropped_rows"] == 54 and len(ur3.meta["dropped_row_indices"]) == 54
    assert ur3.channel_names == tuple(f"Current_J{i}" for i in range(6))
    assert ur3.label_names == ("normal", "protective_stop")
    assert ur3.meta["credit"] == UR3_CREDIT and "CC BY 4.0" in ur3.meta["credit"]
    assert ur3.meta["sha256_matches_published"] is True
    assert 0.99 < ur3.sample_rate_hz < 1.0
    assert "dropped rows" in ur3.summary()


@needs_ur3
def test_ur3_labels_respected(ur3):
    dropped = ur3.meta["dropped_rows"]
    stops = ur3.label_counts()["protective_stop"]
    assert 278 - dropped <= stops <= 278
    assert stops == 278  # no dropped row carries a label
    with pytest.warns(DroppedRowsWarning):
        grip = load_ur3_cobotops(label="grip_lost")
    assert grip.label_names == ("normal", "grip_lost")
    assert grip.label_counts()["grip_lost"] == 243
    with pytest.raises(ValueError, match="label must be one of"):
        load_ur3_cobotops(label="cycle")


@needs_ur3
def test_ur3_segments_split_at_gaps(ur3):
    assert ur3.n_segments == 4
    breaks = sorted(b["dt_s"] for b in ur3.meta["segment_breaks"])
    assert breaks[0] == pytest.approx(9.0, abs=0.1)
    assert breaks[1] == pytest.approx(31.2, abs=0.1)
    assert breaks[2] / 3600 == pytest.approx(5.2, abs=0.05)
    dt = np.diff(ur3.t)
    same = ur3.segment[1:] == ur3.segment[:-1]
    assert dt[same].max() < 3.0 and dt[~same].min() > 9.0


@needs_ur3
@pytest.mark.parametrize("target", ["label", "next"])
def test_ur3_no_window_spans_a_gap(ur3, target):
    length = 60
    X, _ = make_windows(ur3, length, target)
    assert len(X) > 6000
    # rebuild the window ends from the data to check the time spans
    from predictors.datasets import run_ids, window_ends

    ends = window_ends(run_ids(ur3.segment, ur3.split), length, 1 if target == "next" else 0)
    assert len(ends) == len(X)
    last = ends + (1 if target == "next" else 0)
    span = ur3.t[last] - ur3.t[ends - length + 1]
    assert span.max() < 2.1 * length


@needs_ur3
def test_ur3_split_is_chronological(ur3):
    assert (ur3.split == 1).sum() == round(0.2 * len(ur3))
    assert ur3.t[ur3.split == 0].max() < ur3.t[ur3.split == 1].min()
    assert ur3.label_counts(1)["protective_stop"] > 0


@needs_ur3
def test_ur3_found_through_environment_variable(tmp_path, monkeypatch):
    shutil.copy(UR3, tmp_path / ur3_log.UR3_FILENAME)
    monkeypatch.setenv(ur3_log.UR3_ENV_VAR, str(tmp_path))
    assert ur3_log.find_ur3_file() == tmp_path / ur3_log.UR3_FILENAME


def test_ur3_missing_file_says_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.setenv(ur3_log.UR3_ENV_VAR, str(tmp_path / "nowhere.csv"))
    monkeypatch.setattr(ur3_log, "_REPO_ROOT", tmp_path / "repo")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError, match="looked in") as err:
        load_ur3_cobotops()
    assert "nowhere.csv" in str(err.value) and ur3_log.UR3_ENV_VAR in str(err.value)
    with pytest.raises(FileNotFoundError):
        load_ur3_cobotops(tmp_path / "absent.csv")


@needs_ur3
def test_ur3_checksum_mismatch_warns(tmp_path):
    changed = tmp_path / "copy.csv"
    changed.write_bytes(UR3.read_bytes() + b"\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = load_ur3_cobotops(changed)
    assert any("sha256" in str(w.message) for w in caught)
    assert ds.meta["sha256_matches_published"] is False and len(ds) == 7355


@needs_ur3
def test_ur3_file_through_the_generic_loader():
    with pytest.warns(DroppedRowsWarning, match="dropped 54"):
        ds = load_current_log(
            UR3,
            label_column="grip_lost",
            time_column="Timestamp",
            channels=[f"Current_J{i}" for i in range(6)],
            sep=";",
            decimal=",",
        )
    assert ds.label_names == ("False", "True") and ds.label_counts()["True"] == 243
    assert ds.n_segments == 4 and len(ds) == 7355


# ------------------------------------------------------------------------ user logs
def _frame(n=200, nan_rows=(5, 17, 150)) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    df = pd.DataFrame(
        {
            "time_s": np.r_[np.arange(n // 2), np.arange(n // 2) + 1000.0] * 0.05,
            "I1": rng.normal(size=n),
            "I2": rng.normal(size=n),
            "state": np.where(np.arange(n) % 40 < 20, "healthy", "worn"),
        }
    )
    df.loc[list(nan_rows), "I2"] = np.nan
    return df


def _write(df: pd.DataFrame, path):
    if path.suffix == ".csv":
        df.to_csv(path, index=False)
    elif path.suffix == ".parquet":
        df.to_parquet(path)
    else:
        arrays = {c: df[c].to_numpy() for c in df.columns}
        np.savez(path, **{c: a.astype(str) if a.dtype == object else a for c, a in arrays.items()})
    return path


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".npz"])
def test_user_log_round_trip(tmp_path, suffix):
    df = _frame()
    path = _write(df, tmp_path / f"log{suffix}")
    with pytest.warns(DroppedRowsWarning, match="dropped 3 of 200"):
        ds = load_current_log(
            path, label_column="state", time_column="time_s", label_names=["healthy", "worn"]
        )
    keep = df["I2"].notna().to_numpy()
    np.testing.assert_allclose(ds.x, df.loc[keep, ["I1", "I2"]].to_numpy(), rtol=1e-6)
    assert ds.channel_names == ("I1", "I2")
    assert ds.meta["dropped_rows"] == 3 and ds.meta["dropped_row_indices"] == [5, 17, 150]
    expected = (df.loc[keep, "state"] == "worn").to_numpy().astype(int)
    np.testing.assert_array_equal(ds.y, expected)
    assert ds.n_segments == 2 and ds.sample_rate_hz == pytest.approx(20.0)
    assert (ds.split == 1).sum() == round(0.2 * len(ds))
    back = CurrentDataset.load(ds.save(tmp_path / "saved.npz"))
    np.testing.assert_array_equal(back.x, ds.x)
    assert load_current_log(tmp_path / "saved.npz").meta == ds.meta


def test_user_log_npz_with_matrix(tmp_path):
    x = np.random.default_rng(0).normal(size=(50, 3))
    np.savez(
        tmp_path / "m.npz",
        x=x,
        channel_names=np.array(["a", "b", "c"]),
        label=np.repeat([0, 1], 25),
    )
    ds = load_current_log(
        tmp_path / "m.npz", label_column="label", sample_rate_hz=10.0, label_names=("off", "on")
    )
    assert ds.channel_names == ("a", "b", "c") and ds.label_counts() == {"off": 25, "on": 25}
    np.testing.assert_allclose(ds.t[:3], [0.0, 0.1, 0.2])
    np.savez(tmp_path / "bad.npz", x=np.zeros((5, 2, 2)))
    with pytest.raises(ValueError, match=r"shape \(T, C\)"):
        load_current_log(tmp_path / "bad.npz", sample_rate_hz=1.0)
    np.savez(tmp_path / "names.npz", x=np.zeros((5, 2)), channel_names=np.array(["a"]))
    with pytest.raises(ValueError, match="one name per column"):
        load_current_log(tmp_path / "names.npz", sample_rate_hz=1.0)
    np.savez(tmp_path / "pickled.npz", x=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match="pickled"):
        load_current_log(tmp_path / "pickled.npz", sample_rate_hz=1.0)
    (tmp_path / "garbage.npz").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="cannot read"):
        load_current_log(tmp_path / "garbage.npz", sample_rate_hz=1.0)


def test_user_log_options(tmp_path):
    df = _frame(nan_rows=())
    df["run"] = np.repeat([1, 2, 3, 4], 50)
    df["stamp"] = pd.Timestamp("2024-01-01T00:00:00Z") + pd.to_timedelta(df["time_s"], unit="s")
    path = _write(df, tmp_path / "log.parquet")
    ds = load_current_log(
        path,
        label_column="state",
        time_column="stamp",
        channels=["I2"],
        segment_column="run",
        split_by="segment",
    )
    assert ds.channel_names == ("I2",) and ds.n_segments == 4
    for s in range(4):
        assert (ds.split[ds.segment == s] == 1).sum() == 10
    assert ds.meta["time_origin_utc"].startswith("2024-01-01")
    by_label = load_current_log(path, label_column="state", time_column="time_s", split_by="label")
    for k in range(2):
        assert (by_label.split[by_label.y == k] == 1).sum() == 20
    unlabelled = load_current_log(path, time_column="time_s", channels="I1")
    assert unlabelled.y is None and unlabelled.channel_names == ("I1",)
    default = load_current_log(path, label_column="state", time_column="time_s")
    assert default.channel_names == ("I1", "I2", "run")


def test_user_log_bad_input(tmp_path):
    df = _frame(nan_rows=())
    csv = _write(df, tmp_path / "log.csv")
    kw = dict(label_column="state", time_column="time_s")
    with pytest.raises(ValueError, match="unknown log format"):
        load_current_log(shutil.copy(csv, tmp_path / "log.xlsx"), **kw)
    with pytest.raises(FileNotFoundError):
        load_current_log(tmp_path / "missing.csv", **kw)
    (tmp_path / "broken.parquet").write_bytes(b"PAR1 garbage")
    with pytest.raises(ValueError, match="cannot read"):
        load_current_log(tmp_path / "broken.parquet", **kw)
    with pytest.raises(ValueError, match="'nope' is not a column"):
        load_current_log(csv, label_column="nope", time_column="time_s")
    with pytest.raises(ValueError, match="channel 'I9' is not a column"):
        load_current_log(csv, channels=["I1", "I9"], **kw)
    with pytest.raises(ValueError, match=r"unknown label names \['worn'\]"):
        load_current_log(csv, label_names=["healthy", "broken"], **kw)
    with pytest.raises(ValueError, match="column 'state' must be numeric"):
        load_current_log(csv, channels=["I1", "state"], time_column="time_s")
    with pytest.raises(ValueError, match="sample_rate_hz is required"):
        load_current_log(csv, label_column="state")
    with pytest.raises(ValueError, match="split_by"):
        load_current_log(csv, split_by="random", **kw)
    with pytest.raises(ValueError, match="test_fraction"):
        load_current_log(csv, test_fraction=1.0, **kw)
    ints = df.assign(state=np.where(df["state"] == "worn", 3, 0))
    with pytest.raises(ValueError, match=r"index 3, outside 0\.\.1"):
        load_current_log(_write(ints, tmp_path / "ints.csv"), label_names=["a", "b"], **kw)
    back = df.assign(time_s=df["time_s"][::-1].to_numpy())
    with pytest.raises(ValueError, match="strictly increasing"):
        load_current_log(_write(back, tmp_path / "back.csv"), **kw)
    empty = df.assign(I1=np.nan, I2=np.nan)
    with pytest.raises(ValueError, match="every row"):
        load_current_log(_write(empty, tmp_path / "empty.csv"), channels=["I1", "I2"], **kw)
    with pytest.raises(ValueError, match="no numeric current columns"):
        load_current_log(_write(df[["time_s", "state"]], tmp_path / "nocur.csv"), **kw)
