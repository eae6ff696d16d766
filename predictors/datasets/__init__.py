"""Labelled current data sets: the container, windows, real-log loaders and the study's protocol."""

from predictors.datasets.container import (
    TEST,
    TRAIN,
    CurrentDataset,
    chronological_split,
    run_ids,
)
from predictors.datasets.log_table import DroppedRowsWarning
from predictors.datasets.real_logs import load_current_log
from predictors.datasets.study_protocol import (
    STUDY_SCENARIOS,
    record_raw_currents,
    record_study_dataset,
)
from predictors.datasets.ur3 import UR3_CREDIT, load_ur3_cobotops
from predictors.datasets.windows import make_windows, segments_from_gaps, window_ends

__all__ = [
    "STUDY_SCENARIOS",
    "TEST",
    "TRAIN",
    "UR3_CREDIT",
    "CurrentDataset",
    "DroppedRowsWarning",
    "chronological_split",
    "load_current_log",
    "load_ur3_cobotops",
    "make_windows",
    "record_raw_currents",
    "record_study_dataset",
    "run_ids",
    "segments_from_gaps",
    "window_ends",
]
