"""State estimators in one import: the trained :class:`Estimator` (batch and streaming
inference), its :class:`EstimatorSpec`, the ``.safetensors`` file that holds both, and
:func:`fit_estimator`, which trains one on data sets.

Each idea lives in its own module (:mod:`predictors.hyperparams`, :mod:`predictors.scaling`, :mod:`predictors.ensemble`,
:mod:`predictors.task_windows`, :mod:`predictors.estimator_spec`, :mod:`predictors.inference`,
:mod:`predictors.estimator_file`, :mod:`predictors.fitting`); this one gathers their public
names, so that callers need not know the layout.
"""

from __future__ import annotations

from predictors.ensemble import EnsembleEstimator
from predictors.estimator_file import check_estimator_file, load_estimator, save_estimator
from predictors.estimator_spec import FORMAT_NAME, FORMAT_VERSION, EstimatorSpec
from predictors.fitting import FitResult, fit_ensemble, fit_estimator
from predictors.hyperparams import HyperParams
from predictors.inference import Estimator, StreamState
from predictors.models import LAYER_TYPES
from predictors.scaling import RecordingNorm, Scaling, fit_scaling
from predictors.task_windows import TASK_TARGET, build_windows, overlap_gap

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "LAYER_TYPES",
    "TASK_TARGET",
    "EnsembleEstimator",
    "Estimator",
    "EstimatorSpec",
    "FitResult",
    "HyperParams",
    "RecordingNorm",
    "Scaling",
    "StreamState",
    "build_windows",
    "check_estimator_file",
    "fit_ensemble",
    "fit_estimator",
    "fit_scaling",
    "load_estimator",
    "overlap_gap",
    "save_estimator",
]
