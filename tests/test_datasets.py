"""CurrentDataset, windows, the study protocol (on a stand-in environment), command and figure."""

from __future__ import annotations

import json
import os
import zipfile

import gymnasium
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from predictors.datasets import (
    CurrentDataset,
    chronological_split,
    make_windows,
    record_raw_currents,
    record_study_dataset,
    segments_from_gaps,
    window_ends,
)


def make_ds(n=100, c=3, n_seg=2, labelled=True, test_fraction=0.2, seed=0) -> CurrentDataset:
    rng = np.random.default_rng(seed)
    segment = np.repeat(np.arange(n_seg), -(-n // n_seg))[:n]
    y = (segment % 2).astype(np.int64) if labelled else None
    return CurrentDataset(
        x=rng.normal(size=(n, c)).astype(np.float32),
        y=y,
        t=np.arange(n) / 20.0,
        segment=segment,
        split=chronological_split(segment, test_fraction),
        channel_names=tuple(f"J{i + 1}_rms" for i in range(c)),
        label_names=("S1", "S2") if labelled else (),
        sample_rate_hz=20.0,
        meta={"source": "test", "seed": 3},
    )


# ---------------------------------------------------------------------------- container
@pytest.mark.parametrize("labelled", [True, False])
def test_save_load_round_trip(tmp_path, labelled):
    ds = make_ds(labelled=labelled)
    path = ds.save(tmp_path / "d.npz")
    back = CurrentDataset.load(path)
    np.testing.assert_array_equal(back.x, ds.x)
    assert back.x.dtype == np.float32
    if labelled:
        np.testing.assert_array_equal(back.y, ds.y)
        assert back.y.dtype == np.int64
    else:
        assert back.y is None
    for name in ("t", "segment", "split"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ds, name))
    assert back.t.dtype == np.float64 and back.segment.dtype == np.int64
    assert back.split.dtype == np.uint8
    assert back.channel_names == ds.channel_names
    assert back.label_names == ds.label_names
    assert back.sample_rate_hz == 20.0
    assert back.meta == ds.meta
    assert [p.name for p in tmp_path.iterdir()] == ["d.npz"]  # no temporary left behind
    with np.load(path, allow_pickle=False) as npz:  # loads without pickle
        assert json.loads(str(npz["meta"]))["seed"] == 3


def test_failed_save_keeps_old_file(tmp_path, monkeypatch):
    ds = make_ds()
    path = ds.save(tmp_path / "d.npz")
    before = path.read_bytes()

    def boom(member, arr, **kwargs):
        member.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(np.lib.format, "write_array", boom)
    with pytest.raises(OSError, match="disk full"):
        make_ds(seed=1).save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["d.npz"]


def test_corrupt_and_foreign_files_refused(tmp_path):
    good = make_ds().save(tmp_path / "good.npz").read_bytes()
    (tmp_path / "garbage.npz").write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match="not a readable"):
        CurrentDataset.load(tmp_path / "garbage.npz")
    (tmp_path / "cut.npz").write_bytes(good[: len(good) // 2])
    with pytest.raises(ValueError, match="not a readable"):
        CurrentDataset.load(tmp_path / "cut.npz")
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="not a scara-pdm data set"):
        CurrentDataset.load(tmp_path / "foreign.npz")
    np.savez(tmp_path / "pickled.npz", x=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match="not a readable"):
        CurrentDataset.load(tmp_path / "pickled.npz")
    with pytest.raises(FileNotFoundError):
        CurrentDataset.load(tmp_path / "missing.npz")


def test_damaged_array_refused(tmp_path):
    path = make_ds().save(tmp_path / "d.npz")
    with np.load(path) as npz:
        arrays = dict(npz)
    arrays["x"] = arrays["x"].astype(np.float64)
    np.savez(tmp_path / "wrong_dtype.npz", **arrays)
    with pytest.raises(ValueError, match="damaged.*'x'"):
        CurrentDataset.load(tmp_path / "wrong_dtype.npz")
    arrays = dict(np.load(path))
    arrays["y"] = np.full_like(arrays["y"], 7)
    np.savez(tmp_path / "bad_labels.npz", **arrays)
    with pytest.raises(ValueError, match="damaged.*y must be in 0..1"):
        CurrentDataset.load(tmp_path / "bad_labels.npz")
    arrays = dict(np.load(path))
    arrays["format_version"] = np.array(99)
    np.savez(tmp_path / "future.npz", **arrays)
    with pytest.raises(ValueError, match="format version 99"):
        CurrentDataset.load(tmp_path / "future.npz")


def test_zip_member_damage_refused(tmp_path):
    path = make_ds(n=2000).save(tmp_path / "d.npz")
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("x.npy")
    start = info.header_offset + 30 + len(info.filename) + 50
    data[start : start + 40] = b"\x00" * 40
    (tmp_path / "flipped.npz").write_bytes(bytes(data))
    with pytest.raises(ValueError):
        CurrentDataset.load(tmp_path / "flipped.npz")


@pytest.mark.parametrize(
    "change, match",
    [
        ({"x": np.zeros((10,), np.float32)}, "x must have shape"),
        ({"x": np.full((10, 2), np.nan, np.float32)}, "x must be finite"),
        ({"y": np.zeros(9, np.int64)}, "y must have shape"),
        ({"y": np.full(10, 2)}, r"y must be in 0\.\.1"),
        ({"y": np.zeros(10, np.float64)}, "integer label"),
        ({"t": np.zeros(10)}, "strictly increasing"),
        ({"split": np.full(10, 2)}, "only 0"),
        ({"channel_names": ("a",)}, "one name per column"),
        ({"sample_rate_hz": 0.0}, "sample_rate_hz"),
        ({"meta": {"bad": object()}}, "JSON"),
        ({"label_names": ()}, "label_names must not be empty"),
    ],
)
def test_validation(change, match):
    kwargs = dict(
        x=np.zeros((10, 2), np.float32),
        y=np.zeros(10, np.int64),
        t=np.arange(10.0),
        segment=np.zeros(10, np.int64),
        split=np.zeros(10, np.uint8),
        channel_names=("a", "b"),
        label_names=("S1", "S2"),
        sample_rate_hz=20.0,
        meta={},
    )
    kwargs.update(change)
    with pytest.raises(ValueError, match=match):
        CurrentDataset(**kwargs)


def test_time_may_restart_in_a_new_segment():
    t = np.r_[np.arange(5.0), np.arange(5.0)]
    ds = CurrentDataset(
        x=np.zeros((10, 1)),
        y=None,
        t=t,
        segment=np.repeat([0, 1], 5),
        split=np.zeros(10, np.uint8),
        channel_names=("a",),
        label_names=(),
        sample_rate_hz=1.0,
    )
    assert ds.n_segments == 2


def test_subset_and_counts():
    ds = make_ds(n=100, n_seg=2)
    train, test = ds.subset(0), ds.subset(1)
    assert len(train) + len(test) == 100
    assert np.all(train.split == 0) and np.all(test.split == 1)
    assert ds.label_counts() == {"S1": 50, "S2": 50}
    assert ds.label_counts(1) == {"S1": 10, "S2": 10}
    assert test.meta["subset"] == "test"
    with pytest.raises(ValueError, match="split must be 0"):
        ds.subset(2)
    assert "S1" in ds.summary()


def test_chronological_split():
    groups = np.repeat(np.arange(6), 10_000)
    split = chronological_split(groups, 0.2)
    for g in range(6):
        s = split[groups == g]
        assert (s == 0).sum() == 8000 and (s == 1).sum() == 2000
        assert np.all(s[:8000] == 0) and np.all(s[8000:] == 1)
    for bad in (-0.1, 1.0, "0.2", None):
        with pytest.raises(ValueError, match="test_fraction"):
            chronological_split(groups, bad)


# ---------------------------------------------------------------------------- windows
def test_segments_from_gaps():
    t = np.r_[np.arange(10.0), 12.0, 13.0, 100.0, 101.0]
    np.testing.assert_array_equal(segments_from_gaps(t), [0] * 10 + [0, 0, 1, 1])
    np.testing.assert_array_equal(segments_from_gaps(t, 1.5)[-4:], [1, 1, 2, 2])
    with pytest.raises(ValueError, match="gap_factor"):
        segments_from_gaps(t, 1.0)
    with pytest.raises(ValueError, match="strictly increasing"):
        segments_from_gaps(np.array([0.0, 1.0, 1.0]))


@settings(max_examples=100, deadline=None)
@given(
    runs=st.lists(st.tuples(st.integers(0, 3), st.integers(1, 12)), min_size=1, max_size=8),
    length=st.integers(1, 10),
    horizon=st.integers(0, 3),
)
def test_window_ends_brute_force(runs, length, horizon):
    segment = np.concatenate([np.full(n, sid) for sid, n in runs])
    ends = window_ends(segment, length, horizon)
    expected = [
        e
        for e in range(len(segment))
        if e - length + 1 >= 0
        and e + horizon < len(segment)
        and np.all(segment[e - length + 1 : e + horizon + 1] == segment[e])
        # the same id twice apart is two recordings: no change inside the span
        and len(set(np.flatnonzero(np.diff(segment[e - length + 1 : e + horizon + 1])))) == 0
    ]
    np.testing.assert_array_equal(ends, expected)


def test_window_ends_bad_input():
    with pytest.raises(ValueError, match="length"):
        window_ends(np.zeros(5), 0)
    with pytest.raises(ValueError, match="horizon"):
        window_ends(np.zeros(5), 2, -1)


@pytest.mark.parametrize("target", ["label", "next"])
@pytest.mark.parametrize("split", [None, 0, 1])
def test_make_windows_never_cross_segments_or_splits(target, split):
    ds = make_ds(n=120, c=2, n_seg=3)
    length = 7
    X, Y = make_windows(ds, length, target, split)
    ends = window_ends(
        np.cumsum(np.r_[0, (np.diff(ds.segment) != 0) | (np.diff(ds.split) != 0)]),
        length,
        1 if target == "next" else 0,
    )
    if split is not None:
        ends = ends[ds.split[ends] == split]
    assert X.shape == (len(ends), length, 2) and X.dtype == np.float32
    for i, e in enumerate(ends):
        span = slice(e - length + 1, e + 2 if target == "next" else e + 1)
        assert len(set(ds.segment[span])) == 1 and len(set(ds.split[span])) == 1
        np.testing.assert_array_equal(X[i], ds.x[e - length + 1 : e + 1])
        if target == "label":
            assert Y[i] == ds.y[e]
        else:
            np.testing.assert_array_equal(Y[i], ds.x[e + 1])
    assert Y.dtype == (np.int64 if target == "label" else np.float32)
    if target == "next":
        assert Y.shape == (len(ends), 2)


def test_make_windows_counts_and_stride():
    ds = make_ds(n=100, n_seg=2)  # segments of 50, each 40 train + 10 test
    X, _ = make_windows(ds, 10, "label", 0)
    assert len(X) == 2 * (40 - 9)
    X, _ = make_windows(ds, 10, "label", 1)
    assert len(X) == 2 * (10 - 9)
    Xs, _ = make_windows(ds, 10, "label", 0, stride=5)
    assert len(Xs) == 2 * 7
    X, Y = make_windows(ds, 50, "next")
    assert X.shape == (0, 50, 3) and Y.shape == (0, 3)


def test_make_windows_bad_input():
    ds = make_ds(labelled=False)
    with pytest.raises(ValueError, match="labelled"):
        make_windows(ds, 5, "label")
    X, Y = make_windows(ds, 5, "next", 0)
    assert len(X) == len(Y) > 0
    with pytest.raises(ValueError, match="target"):
        make_windows(ds, 5, "state")
    with pytest.raises(ValueError, match="split"):
        make_windows(ds, 5, "next", 3)
    with pytest.raises(ValueError, match="length"):
        make_windows(ds, 0, "next")


# ------------------------------------------------------------------- study protocol
class StandInCurrentEnv(gymnasium.Env):
    """The contract of ScaraCurrent-v0 in miniature: a level per scenario, noise and spikes."""

    metadata: dict = {"render_modes": []}

    def __init__(self, sensor_mode="rms", max_steps=1000, adc_rate=240.0, randomize=False):
        self.adc_rate = float(adc_rate)
        self.decision_period = 1.0
        self.channel_names = ("J1_rms", "J2_rms", "J3_rms", "J4_rms")
        n = int(self.adc_rate * self.decision_period)
        self.observation_space = gymnasium.spaces.Dict(
            {"currents": gymnasium.spaces.Box(-np.inf, np.inf, (n, 4), np.float32)}
        )
        self.action_space = gymnasium.spaces.Discrete(3)
        self.max_steps = max_steps
        self.scenario = "S1"

    def _obs(self):
        n = self.observation_space["currents"].shape[0]
        level = float(self.scenario[1:])
        cur = level + 0.01 * self.np_random.normal(size=(n, 4))
        blocks = self.np_random.choice(n // 12, size=3, replace=False)  # one spike per block
        cur[blocks * 12 + self.np_random.integers(0, 12, 3), 0] += 50.0
        return {"currents": cur.astype(np.float32)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.scenario = (options or {}).get("scenario", "S1")
        self.steps = 0
        return self._obs(), {"state": self.scenario}

    def step(self, action):
        self.steps += 1
        return self._obs(), 0.0, False, self.steps >= self.max_steps, {"state": self.scenario}


STAND_IN = "StandInScaraCurrent-v0"
if STAND_IN not in gymnasium.registry:
    gymnasium.register(STAND_IN, entry_point=StandInCurrentEnv)


def test_record_study_dataset_on_stand_in():
    ds = record_study_dataset(seed=1, samples_per_state=200, progress=False, env_id=STAND_IN)
    assert ds.x.shape == (1200, 4) and ds.x.dtype == np.float32
    assert ds.label_names == ("S1", "S2", "S3", "S4", "S5", "S6")
    assert ds.channel_names == ("J1_rms", "J2_rms", "J3_rms", "J4_rms")
    assert ds.sample_rate_hz == 20.0
    for k in range(6):
        rows = ds.y == k
        assert rows.sum() == 200
        assert (ds.split[rows] == 0).sum() == 160 and np.all(ds.split[rows][160:] == 1)
        # spikes removed: each state's filtered currents sit at its level
        np.testing.assert_allclose(ds.x[rows], k + 1, atol=0.05)
    assert ds.n_segments == 6
    assert np.all(np.diff(ds.t) > 0)
    np.testing.assert_allclose(np.diff(ds.t[:200]), 0.05)
    m = ds.meta
    assert m["seed"] == 1 and m["raw_sample_rate_hz"] == 240.0 and m["sample_rate_hz"] == 20.0
    assert m["filter"] == {"name": "anti_pulse_average", "n": 12}
    assert m["env_config"]["sensor_mode"] == "rms" and m["package_version"]
    assert m["label_names"] == list(ds.label_names) and m["state_mismatch_steps"] == 0


def test_record_study_same_seed_same_bytes_and_truncation_segments(tmp_path):
    kwargs = dict(
        samples_per_state=50,
        progress=False,
        env_id=STAND_IN,
        env_kwargs={"max_steps": 1},
        scenarios=("S1", "S2"),
    )
    a = record_study_dataset(seed=4, **kwargs)
    b = record_study_dataset(seed=4, **kwargs)
    assert a.save(tmp_path / "a.npz").read_bytes() == b.save(tmp_path / "b.npz").read_bytes()
    assert a.n_segments == 6  # 20 samples per 1-step episode: 3 episodes per state
    assert [s["samples"] for s in a.meta["segments"]] == [20, 20, 10] * 2
    assert len({s["reset_seed"] for s in a.meta["segments"]}) == 6
    for k in range(2):
        assert (a.split[a.y == k] == 1).sum() == 10
    X, _ = make_windows(a, 5, "label")
    assert len(X) == 2 * (16 + 16 + 6)  # runs of 20, 20, 10: windows stay inside each
    c = record_study_dataset(seed=5, **kwargs)
    assert not np.array_equal(a.x, c.x)


def test_record_study_filter_n_and_bad_input():
    ds = record_study_dataset(
        samples_per_state=30, filter_n=8, progress=False, env_id=STAND_IN, scenarios=("S3",)
    )
    assert ds.sample_rate_hz == 30.0 and len(ds) == 30
    with pytest.raises(ValueError, match="n must be an integer in 3..14"):
        record_study_dataset(filter_n=2, env_id=STAND_IN)
    with pytest.raises(ValueError, match="samples_per_state"):
        record_study_dataset(samples_per_state=0, env_id=STAND_IN)
    with pytest.raises(ValueError, match="seed"):
        record_study_dataset(seed=-1, env_id=STAND_IN)
    with pytest.raises(ValueError, match="test_fraction"):
        record_study_dataset(test_fraction=1.5, env_id=STAND_IN)
    with pytest.raises(ValueError, match="not a registered"):
        record_study_dataset(env_id="NoSuchEnv-v0")


def test_record_raw_currents_on_stand_in():
    raw, rate, channels = record_raw_currents("S2", n_steps=2, env_id=STAND_IN)
    assert raw.shape == (480, 4) and rate == 240.0 and len(channels) == 4
    assert raw.max() > 40  # spikes are still there


# ---------------------------------------------------------------------- command and figure
def test_dataset_command_from_csv(tmp_path, capsys):
    from agents.cli import main

    rng = np.random.default_rng(0)
    lines = ["time,J1,J2,state"] + [
        f"{i * 0.05:.2f},{rng.normal():.4f},{rng.normal():.4f},{'S1' if i < 50 else 'S2'}"
        for i in range(100)
    ]
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "sub" / "d.npz"
    rc = main(
        [
            "dataset",
            "--from-log",
            str(tmp_path / "log.csv"),
            "--label-column",
            "state",
            "--time-column",
            "time",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "written:" in text and "S2" in text
    ds = CurrentDataset.load(out)
    assert ds.label_counts() == {"S1": 50, "S2": 50} and ds.channel_names == ("J1", "J2")
    rc = main(
        [
            "dataset",
            "--from-log",
            str(tmp_path / "log.csv"),
            "--label-column",
            "nope",
            "--time-column",
            "time",
            "--out",
            str(tmp_path / "e.npz"),
        ]
    )
    assert rc == 2 and "nope" in capsys.readouterr().err
    assert not (tmp_path / "e.npz").exists()


def test_dataset_command_study_on_stand_in(tmp_path, capsys):
    from agents.cli import main

    out = tmp_path / "study.npz"
    rc = main(
        [
            "dataset",
            "--protocol",
            "study",
            "--samples-per-state",
            "40",
            "--seed",
            "2",
            "--randomize",
            "--no-progress",
            "--env-id",
            STAND_IN,
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    ds = CurrentDataset.load(out)
    assert len(ds) == 240 and ds.meta["env_kwargs"]["randomize"] is True
    assert "S6" in capsys.readouterr().out


def test_plot_raw_vs_filtered(tmp_path):
    from predictors.figures_data import plot_raw_vs_filtered

    rng = np.random.default_rng(0)
    raw = np.sin(np.arange(480) / 40.0) + 0.05 * rng.normal(size=480)
    raw[rng.integers(0, 480, 6)] += 5.0
    path = plot_raw_vs_filtered(raw, 240.0, (4, 8, 12), tmp_path / "fig4.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    two = plot_raw_vs_filtered(
        np.c_[raw, -raw], 240.0, path=tmp_path / "f2.png", channel_names=("J1_rms", "J2_rms")
    )
    assert two.stat().st_size > 0
    assert sorted(os.listdir(tmp_path)) == ["f2.png", "fig4.png"]
    with pytest.raises(ValueError, match="n must be"):
        plot_raw_vs_filtered(raw, 240.0, (2,), tmp_path / "x.png")
    with pytest.raises(ValueError, match="sample_rate_hz"):
        plot_raw_vs_filtered(raw, -1.0, path=tmp_path / "x.png")
    with pytest.raises(ValueError, match="raw must have"):
        plot_raw_vs_filtered(np.zeros((10, 2, 2)), 240.0, path=tmp_path / "x.png")


# ------------------------------------------------------------ the real simulator
def _simulator_ready() -> bool:
    try:
        import scara_gym  # noqa: F401

        return "ScaraCurrent-v0" in gymnasium.registry
    except Exception:
        return False


needs_simulator = pytest.mark.skipif(not _simulator_ready(), reason="ScaraCurrent-v0 not available")


@needs_simulator
def test_record_study_dataset_on_the_simulator(tmp_path):
    ds = record_study_dataset(seed=0, samples_per_state=200, progress=False)
    assert ds.x.shape == (1200, len(ds.channel_names)) and ds.x.dtype == np.float32
    assert ds.channel_names == ("J1_rms", "J2_rms", "J3_rms", "J4_rms")
    assert ds.label_names == ("S1", "S2", "S3", "S4", "S5", "S6")
    assert ds.sample_rate_hz == pytest.approx(ds.meta["raw_sample_rate_hz"] / 12)
    for k in range(6):
        rows = ds.y == k
        assert rows.sum() == 200 and (ds.split[rows] == 1).sum() == 40
        assert np.all(ds.split[rows][:160] == 0)
        assert len(set(ds.segment[rows]) & set(ds.segment[~rows])) == 0  # own segments
    m = ds.meta
    assert m["env_id"] == "ScaraCurrent-v0" and m["env_config"]["sensor_mode"] == "rms"
    assert m["seed"] == 0 and m["filter"]["n"] == 12 and m["package_version"]
    assert m["state_mismatch_steps"] == 0
    back = CurrentDataset.load(ds.save(tmp_path / "study.npz"))
    np.testing.assert_array_equal(back.x, ds.x)
    X, y = make_windows(ds, 20, "label", 0)
    assert X.shape == (6 * (160 - 19), 20, 4)


@needs_simulator
def test_record_raw_currents_on_the_simulator():
    raw, rate, channels = record_raw_currents("S2", n_steps=2)
    assert raw.shape == (2 * int(rate), len(channels)) and raw.dtype == np.float32
