"""Property-based checks of the log loader and the data set files: any CSV a user hands over is
either read (finite currents, labels in range, windows inside segments) or refused with a
ValueError; saving never leaves a half-written file."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from predictors.datasets import CurrentDataset, load_current_log, make_windows

SETTINGS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

cells = st.one_of(
    st.floats(-50, 50, allow_nan=False).map(lambda v: f"{v:.4g}"),
    st.sampled_from(["", "nan", "inf", "abc", "1e400", "-0", " 3 "]),
)
rows = st.lists(
    st.tuples(cells, cells, st.sampled_from(["idle", "move", "stop", ""]), cells),
    min_size=0,
    max_size=30,
)


@SETTINGS
@given(rows, st.booleans())
def test_any_csv_loads_or_raises_value_error(tmp_path_factory, table, with_time):
    path = tmp_path_factory.mktemp("logs") / "log.csv"
    header = "current_a,current_b,state,t\n"
    body = "".join(f"{a},{b},{s},{t}\n" for a, b, s, t in table)
    path.write_text(header + body)
    kwargs = {"label_column": "state", "channels": ["current_a", "current_b"]}
    kwargs.update({"time_column": "t"} if with_time else {"sample_rate_hz": 10.0})
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = load_current_log(path, **kwargs)
    except ValueError:
        return
    assert np.all(np.isfinite(ds.x)) and ds.x.shape[1] == 2
    assert ds.y is not None and np.all((ds.y >= 0) & (ds.y < len(ds.label_names)))
    for split in (0, 1):
        X, y = make_windows(ds, 1, target="label", split=split)
        assert X.shape[0] == y.shape[0]


@SETTINGS
@given(st.integers(1, 40), st.integers(1, 5))
def test_saving_is_atomic_and_round_trips(tmp_path_factory, n, c):
    folder = tmp_path_factory.mktemp("save")
    rng = np.random.default_rng(n * 10 + c)
    ds = CurrentDataset(
        x=rng.normal(size=(n, c)).astype(np.float32),
        y=rng.integers(0, 2, n).astype(np.int64),
        t=np.arange(n, dtype=np.float64),
        segment=np.zeros(n, dtype=np.int64),
        split=np.zeros(n, dtype=np.uint8),
        channel_names=tuple(f"ch{i}" for i in range(c)),
        label_names=("a", "b"),
        sample_rate_hz=1.0,
        meta={"source": "test"},
    )
    path = ds.save(folder / "d.npz")
    back = CurrentDataset.load(path)
    np.testing.assert_array_equal(back.x, ds.x)
    assert sorted(p.name for p in folder.iterdir()) == ["d.npz"]


def test_truncated_data_set_file_is_refused(tmp_path):
    ds = CurrentDataset(
        x=np.ones((8, 2), np.float32),
        y=None,
        t=np.arange(8.0),
        segment=np.zeros(8, np.int64),
        split=np.zeros(8, np.uint8),
        channel_names=("a", "b"),
        label_names=(),
        sample_rate_hz=1.0,
        meta={},
    )
    path = ds.save(tmp_path / "d.npz")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError):
        CurrentDataset.load(path)
