"""Reading a log's columns: a named column found (up to spaces), the current columns chosen when
none are named, numeric cells, time as seconds or ISO 8601 date-times, and labels as names or
indices. A cell that is not what its column needs is a ValueError naming the column, the row
as the user counts it and the text."""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd


def resolve_column(df: pd.DataFrame, name: str, what: str) -> str:
    if name in df.columns:
        return name
    stripped = [c for c in df.columns if str(c).strip() == str(name).strip()]
    if len(stripped) == 1:
        return stripped[0]
    shown = ", ".join(repr(str(c)) for c in list(df.columns)[:40])
    raise ValueError(f"{what} {name!r} is not a column of the log; columns are: {shown}")


def row_name(source: Path, position: int) -> str:
    """Row ``position`` (0-based, of the table) as a user counts it in ``source``: in a CSV the
    header is row 1, in other formats the first row of data is."""
    name = source.name.lower()
    if ".csv" in name or ".tsv" in name:
        return f"row {position + 2} of {source.name} (the header is row 1)"
    return f"row {position + 1} of {source.name}"


def _is_text(series: pd.Series) -> bool:
    import pandas as pd

    return series.dtype == object or pd.api.types.is_string_dtype(series.dtype)


def _cell_number(value: object) -> float | None:
    """A cell as a number: NaN for an empty one, None for one that is not a number."""
    if isinstance(value, str):
        text = value.strip()
        if not text:
            return np.nan
        try:
            return float(text)
        except ValueError:
            return None
    if value is None or value is np.nan:
        return np.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        import pandas as pd

        return np.nan if pd.isna(value) is True else None


def _text_numbers(series: pd.Series) -> tuple[np.ndarray, list[int]]:
    """A text column's cells as numbers (empty cells NaN) and the positions of the cells that
    are not numbers."""
    cells = [_cell_number(v) for v in series.to_numpy(dtype=object)]
    bad = [i for i, v in enumerate(cells) if v is None]
    values = np.array([np.nan if v is None else v for v in cells], dtype=np.float64)
    return values, bad


def _not_a_number(
    series: pd.Series,
    column: str,
    source: Path,
    position: int,
    role: str = "column",
    rule: str = "must be numeric",
) -> ValueError:
    """The error for the cell at ``position``: the column, its ``rule``, the row and the text."""
    text = str(series.iloc[position])
    hint = ""
    if "," in text and _cell_number(text.replace(",", ".")) is not None:
        hint = " (a decimal comma? give decimal=',' / --decimal ,)"
    where = row_name(source, position)
    return ValueError(f"{role} {column!r} {rule}: {where} holds {text!r}{hint}")


def numeric_column(series: pd.Series, column: str, source: Path) -> np.ndarray:
    """A used column as float64 (empty cells NaN); a cell that is not a number is an error
    naming the column, its row and its text. Text that all reads as numbers is converted."""
    import pandas as pd

    if series.dtype == bool:
        return series.to_numpy(dtype=np.float64)
    if pd.api.types.is_numeric_dtype(series.dtype):
        return series.to_numpy(dtype=np.float64, na_value=np.nan)
    if _is_text(series):
        values, bad = _text_numbers(series)
        if bad:
            raise _not_a_number(series, column, source, bad[0])
        return values
    try:
        values = pd.to_numeric(series, errors="raise")
    except (ValueError, TypeError) as err:
        raise ValueError(f"column {column!r} must be numeric: {err}") from err
    return np.asarray(values, dtype=np.float64)


#: Column names that read as a time axis (case and surrounding spaces ignored, an optional
#: unit such as ``_s``, `` [s]`` or `` (ms)``): without ``time_column`` such a column is not
#: taken for a current channel.
TIME_LIKE = re.compile(r"^(t|time|times|timestamp|datetime)(_?(s|ms|us|ns)|\s*[\[(][^\])]*[\])])?$")


def auto_channels(df: pd.DataFrame, used: dict[str, str], source: Path) -> list[str]:
    """The current columns when none are named: every column with numbers that is not the
    label, time or segment column. Text columns without a single number are left out (with a
    warning); a column of numbers with a cell of text is an error naming the cell; without a
    time column, one named like a time axis (:data:`TIME_LIKE`) must be named as one or left
    out by naming the channels."""
    import pandas as pd

    chosen, text_columns = [], []
    for c in df.columns:
        series = df[c]
        if c in used.values() or series.dtype == bool or series.isna().all():
            continue
        if _is_text(series):
            values, bad = _text_numbers(series)
            if np.isnan(values).all():
                text_columns.append(str(c))
                continue
            if bad:
                raise _not_a_number(series, str(c), source, bad[0])
        elif not pd.api.types.is_numeric_dtype(series.dtype):
            continue
        if "time_column" not in used and TIME_LIKE.match(str(c).strip().lower()):
            raise ValueError(
                f"column {str(c)!r} of {source.name} looks like a time column, not a current: "
                "give it as the time column (time_column=, --time-column) or name the current "
                "columns (channels=, --channels)"
            )
        chosen.append(c)
    if text_columns:
        warnings.warn(
            f"{source.name}: columns {text_columns} hold text, not numbers: not read as "
            "current channels",
            stacklevel=4,
        )
    return chosen


_TIME_RULE = "must hold seconds or ISO 8601 date-times"


def time_seconds(series: pd.Series, column: str, source: Path) -> tuple[np.ndarray, str | None]:
    import pandas as pd

    if pd.api.types.is_numeric_dtype(series) and series.dtype != bool:
        return series.to_numpy(dtype=np.float64, na_value=np.nan), None
    if _is_text(series):
        values, bad = _text_numbers(series)
        if not bad:
            return values, None
        if len(bad) < int(series.notna().sum()):  # numbers with some text among them
            raise _not_a_number(series, column, source, bad[0], "time column", _TIME_RULE)
    stamps = pd.to_datetime(series, utc=True, format="ISO8601", errors="coerce")
    blank = series.map(lambda v: isinstance(v, str) and not v.strip()).to_numpy(dtype=bool)
    wrong = np.flatnonzero(stamps.isna().to_numpy() & series.notna().to_numpy() & ~blank)
    if wrong.size:
        raise _not_a_number(series, column, source, int(wrong[0]), "time column", _TIME_RULE)
    valid = stamps.dropna()
    if valid.empty:
        return np.full(len(series), np.nan), None
    t0 = valid.iloc[0]
    seconds = (stamps - t0).dt.total_seconds().to_numpy(dtype=np.float64, na_value=np.nan)
    return seconds, t0.isoformat()


def label_indices(
    series: pd.Series, column: str, label_names: tuple[str, ...] | None
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Label indices and names for the kept (non-missing) values of ``series``."""
    import pandas as pd

    values = series.to_numpy()
    integer = pd.api.types.is_integer_dtype(series) or (
        pd.api.types.is_float_dtype(series) and np.all(np.mod(values.astype(float), 1) == 0)
    )
    if integer and series.dtype != bool:
        ints = values.astype(np.int64)
        if label_names is None:
            uniq = np.unique(ints)
            return np.searchsorted(uniq, ints).astype(np.int64), tuple(str(u) for u in uniq)
        bad = (ints < 0) | (ints >= len(label_names))
        if bad.any():
            raise ValueError(
                f"label column {column!r} holds index {int(ints[bad][0])}, outside "
                f"0..{len(label_names) - 1} (label_names {list(label_names)})"
            )
        return ints, label_names
    text = np.array([str(v) for v in values], dtype=object)
    if label_names is None:
        label_names = tuple(sorted(set(text.tolist())))
    lookup = {name: i for i, name in enumerate(label_names)}
    unknown = sorted({v for v in text.tolist() if v not in lookup})
    if unknown:
        raise ValueError(
            f"label column {column!r} holds unknown label names {unknown[:10]}; "
            f"label_names are {list(label_names)}"
        )
    return np.array([lookup[v] for v in text], dtype=np.int64), label_names
