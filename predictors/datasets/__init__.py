"""Labelled current data sets: the container, windows, real-log loaders and the study's protocol."""

from predictors.datasets.container import (
    TEST,
    TRAIN,
    CurrentDataset,
    chronological_split,
    run_ids,
)
from predictors.datasets.log_table import ChannelsPickedWarning, DroppedRowsWarning
from predictors.datasets.real_logs import load_current_log
from predictors.datasets.splits import (
    CV_KINDS,
    Fold,
    SplitSpec,
    fold_dataset,
    make_folds,
    split_counts,
    split_spec,
    validation_parts,
)
from predictors.datasets.study_protocol import (
    STUDY_SCENARIOS,
    record_raw_currents,
    record_study_dataset,
)
from predictors.datasets.ur3 import UR3_CREDIT, load_ur3_cobotops
from predictors.datasets.windows import make_windows, segments_from_gaps, window_ends

__all__ = [
    "CV_KINDS",
    "STUDY_SCENARIOS",
    "TEST",
    "TRAIN",
    "UR3_CREDIT",
    "ChannelsPickedWarning",
    "CurrentDataset",
    "DroppedRowsWarning",
    "Fold",
    "SplitSpec",
    "chronological_split",
    "fold_dataset",
    "load_current_log",
    "load_ur3_cobotops",
    "make_folds",
    "make_windows",
    "record_raw_currents",
    "record_study_dataset",
    "run_ids",
    "segments_from_gaps",
    "split_counts",
    "split_spec",
    "validation_parts",
    "window_ends",
]
