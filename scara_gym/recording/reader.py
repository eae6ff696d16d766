"""Reading a recording back: :func:`read_rrd` (entities as Arrow tables) and :func:`describe_rrd`.

A file that is not a ``.rrd`` file, is cut short, or lacks the footer Rerun writes when a
recording ends (a killed writer) raises ValueError naming it.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scara_gym.faults.obstruction import JOINT_NAMES
from scara_gym.recording.entities import EVENTS, SIM_TIME, STEP, joint_entity
from scara_gym.recording.sdk import import_rerun

NS_PER_S = 1e9


@dataclass(frozen=True)
class RrdContents:
    """A recording read back from a ``.rrd`` file: per entity path, its rows as Arrow tables.

    ``temporal`` rows are ordered by ``step`` then ``sim_time`` and lack Rerun's row ids (which
    hold the wall-clock time of logging), so two recordings of the same seed compare equal.
    """

    application_id: str
    recording_id: str
    temporal: dict[str, Any]
    static: dict[str, Any]

    def column(self, entity: str, component: str) -> list:
        """One component of an entity's temporal rows as Python values (e.g. ``"Scalars:scalars"``)."""
        table = self.temporal.get(entity if entity.startswith("/") else f"/{entity}")
        if table is None:
            raise KeyError(f"entity {entity!r} is not in the recording")
        return table.column(component).to_pylist()

    def texts(self) -> list[str]:
        """The event log's entries, in order."""
        return [t[0] for t in self.column(EVENTS, "TextLog:text")]


def _unreadable(path: Path, why: str) -> ValueError:
    first_line = why.strip().splitlines()[0] if why.strip() else "unknown reason"
    return ValueError(f"{str(path)!r} is not a readable, complete Rerun recording: {first_line}")


def read_rrd(path: str | os.PathLike) -> RrdContents:
    """Read the recording (not the blueprint) in a ``.rrd`` file.

    Raises FileNotFoundError if there is no such file and ValueError if it is not a complete
    Rerun recording (garbage, cut short, or without its footer).
    """
    import pyarrow as pa

    import_rerun()
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {str(path)!r}")
    parts: dict[tuple[str, bool], list] = {}
    try:
        with warnings.catch_warnings():  # the footer check below says it better
            warnings.simplefilter("ignore")
            reader = RrdReader(path)
        stores = reader.recordings()
        any_stores = stores + reader.blueprints()
        try:
            if any_stores:  # a store's manifest is in the footer written when a recording ends
                reader.store(store=any_stores[0])
        except RuntimeError as err:
            raise _unreadable(
                path, "it ends without the footer written on close (its writer was stopped early)"
            ) from err
        if not stores:
            raise _unreadable(path, "it holds no recording")
        for chunk in reader.stream(store=stores[0]):
            batch = chunk.to_record_batch()
            keep = [n for n in batch.schema.names if n != "rerun.controls.RowId"]
            parts.setdefault((chunk.entity_path, chunk.is_static), []).append(
                pa.Table.from_batches([batch.select(keep)])
            )
    except RuntimeError as err:
        raise _unreadable(path, str(err)) from err
    temporal, static = {}, {}
    for (entity, is_static), tables in sorted(parts.items()):
        table = pa.concat_tables(
            [t.replace_schema_metadata(None) for t in tables], promote_options="default"
        )
        if is_static:
            static[entity] = table
        else:
            order = [(c, "ascending") for c in (STEP, SIM_TIME) if c in table.column_names]
            temporal[entity] = table.sort_by(order) if order else table
    store = stores[0]
    return RrdContents(store.application_id, store.recording_id, temporal, static)


def describe_rrd(contents: RrdContents) -> str:
    """A short, human-readable account of what a recording holds."""
    lines = [f"recording {contents.recording_id} ({contents.application_id})"]
    steps, times = set(), []
    for table in contents.temporal.values():
        if STEP in table.column_names:
            steps.update(table.column(STEP).to_pylist())
        if SIM_TIME in table.column_names and table.num_rows:
            col = table.column(SIM_TIME).cast("int64").to_numpy()
            times += [col.min(), col.max()]
    if times:
        lines.append(
            f"  {len(steps)} periods (steps {min(steps)}..{max(steps)}), "
            f"sim time {min(times) / NS_PER_S:.2f}..{max(times) / NS_PER_S:.2f} s"
        )
    for joint in JOINT_NAMES:
        entity = f"/{joint_entity(joint, 'current/raw')}"
        if entity in contents.temporal:
            values = contents.column(entity, "Scalars:scalars")
            width = len(values[0]) if values else 0
            lines.append(f"  {joint}: {len(values)} current samples x {width} channel(s)")
    lines.append(f"  {len(contents.temporal)} entities with data over time:")
    lines += [f"    {e}" for e in contents.temporal]
    if f"/{EVENTS}" in contents.temporal:
        texts = contents.texts()
        lines.append(f"  {len(texts)} events:")
        lines += [f"    {t}" for t in texts]
    return "\n".join(lines)
