"""The estimator file: one ``.safetensors`` file with the weights and the
:class:`~predictors.estimator_spec.EstimatorSpec`, written atomically and loaded without pickle.

The file's string metadata holds ``"scara_pdm"``: the spec's JSON, and ``"sha256"``: a digest
of that JSON and every tensor's bytes, so that a tampered or truncated file is refused instead
of giving silently wrong predictions. An ensemble's members are stored side by side, member
``i``'s tensors under ``member<i>.``.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import torch

from predictors.datasets.atomic import atomic_write
from predictors.ensemble import EnsembleEstimator, member_spec
from predictors.estimator_spec import FORMAT_NAME, EstimatorSpec
from predictors.inference import Estimator
from predictors.models import build_model, validate_layer, validate_task
from predictors.training import resolve_device

_META_KEY = "scara_pdm"
_DIGEST_KEY = "sha256"
_MEMBER_PREFIX = "member"


def _member_key(i: int, name: str) -> str:
    return f"{_MEMBER_PREFIX}{i}.{name}"


def digest(meta_json: str, tensors: dict[str, torch.Tensor]) -> str:
    """The SHA-256 (hex) of the spec's JSON and of every tensor's name, shape and bytes, in
    name order."""
    h = hashlib.sha256(meta_json.encode("utf-8"))
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous()
        h.update(name.encode("utf-8"))
        h.update(str(tuple(t.shape)).encode("ascii"))
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def read_safetensors(
    path: Path, meta_key: str, format_name: str, what: str = "estimator"
) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """The tensors and the header's metadata of the safetensors file ``path``, which must hold
    ``meta_key``; no pickled code is executed. FileNotFoundError names ``what`` for a missing
    file, ValueError a corrupt one or one of another format (``format_name``)."""
    from safetensors import SafetensorError
    from safetensors.torch import load

    if not path.is_file():
        raise FileNotFoundError(f"{what} file not found: {path}")
    data = path.read_bytes()
    try:
        tensors = load(data)
        header_len = int.from_bytes(data[:8], "little")
        header = json.loads(data[8 : 8 + header_len])
    except (SafetensorError, ValueError, OverflowError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} is not a readable safetensors file (corrupt?): {err}") from err
    meta = header.get("__metadata__") or {}
    if meta_key not in meta:
        raise ValueError(f"{path} is not a {format_name} file (no '{meta_key}' metadata)")
    return tensors, meta


def check_digest(
    path: Path, meta: dict[str, str], tensors: dict[str, torch.Tensor], meta_key: str
) -> None:
    """ValueError where the stored digest is not that of ``meta[meta_key]`` and ``tensors``."""
    if meta.get(_DIGEST_KEY) != digest(meta[meta_key], tensors):
        raise ValueError(f"{path} fails its integrity check (sha256): the file was altered")


def _tensors(estimator: Estimator | EnsembleEstimator) -> dict[str, torch.Tensor]:
    def cpu(model: torch.nn.Module) -> dict[str, torch.Tensor]:
        return {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}

    if isinstance(estimator, EnsembleEstimator):
        return {
            _member_key(i, k): v
            for i, m in enumerate(estimator.members)
            for k, v in cpu(m.model).items()
        }
    if not isinstance(estimator, Estimator):
        raise ValueError(
            f"estimator must be an Estimator or EnsembleEstimator, got {type(estimator).__name__}"
        )
    return cpu(estimator.model)


def save_estimator(path: str | os.PathLike, estimator: Estimator | EnsembleEstimator) -> Path:
    """Write ``estimator`` (one network or a seed ensemble) to one ``.safetensors`` file; a
    temporary file is renamed onto ``path`` only once complete."""
    from safetensors.torch import save

    path = Path(path)
    tensors = _tensors(estimator)
    meta_json = estimator.spec.to_json()
    blob = save(tensors, metadata={_META_KEY: meta_json, _DIGEST_KEY: digest(meta_json, tensors)})
    with atomic_write(path) as handle:
        handle.write(blob)
    return path


def load_estimator(
    path: str | os.PathLike,
    *,
    layer: str | None = None,
    task: str | None = None,
    device: str = "cpu",
) -> Estimator | EnsembleEstimator:
    """Load and verify an estimator file; no pickled code is executed.

    A file of a seed ensemble gives an :class:`~predictors.ensemble.EnsembleEstimator`, any
    other an :class:`~predictors.inference.Estimator`. ``layer``/``task``, when given, must
    match the file's. Raises FileNotFoundError for a missing file and ValueError for a corrupt
    or tampered file, another format or version, or a mismatch of architecture.
    """
    path = Path(path)
    tensors, meta = read_safetensors(path, _META_KEY, FORMAT_NAME)
    try:
        spec = EstimatorSpec.from_json(meta[_META_KEY])
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err
    check_digest(path, meta, tensors, _META_KEY)
    if layer is not None and validate_layer(layer) != spec.model.layer:
        raise ValueError(f"{path} holds a {spec.model.layer!r} estimator, not {layer!r}")
    if task is not None and validate_task(task) != spec.task:
        raise ValueError(f"{path} holds a {spec.task!r} estimator, not {task!r}")
    n = spec.n_members
    models = [build_model(spec.model) for _ in range(n)]
    if n == 1:
        expected = {k: tuple(v.shape) for k, v in models[0].state_dict().items()}
    else:
        expected = {
            _member_key(i, k): tuple(v.shape)
            for i, m in enumerate(models)
            for k, v in m.state_dict().items()
        }
    found = {k: tuple(v.shape) for k, v in tensors.items()}
    if expected != found:
        missing = sorted(set(expected) - set(found))
        extra = sorted(set(found) - set(expected))
        wrong = sorted(k for k in set(expected) & set(found) if expected[k] != found[k])
        raise ValueError(
            f"{path}: weights do not fit the declared {spec.model.layer!r} architecture "
            f"(missing {missing}, unexpected {extra}, wrong shape {wrong})"
        )
    target = resolve_device(device)
    if n == 1:
        models[0].load_state_dict(tensors)
        return Estimator(models[0].to(target), spec)
    single = member_spec(spec)
    members = []
    for i, m in enumerate(models):
        prefix = _member_key(i, "")
        m.load_state_dict({k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)})
        members.append(Estimator(m.to(target), single))
    return EnsembleEstimator(members, spec)


def check_estimator_file(
    path: str | os.PathLike, *, layer: str | None = None, task: str | None = None
) -> EstimatorSpec:
    """Refuse a bad estimator file before any work starts: every check of
    :func:`load_estimator` (format, metadata, digest, the weights against the declared
    architecture, ``layer``/``task`` when given), at the cost of loading a small network.
    Returns the file's spec; raises FileNotFoundError or a ValueError naming the file."""
    return load_estimator(path, layer=layer, task=task).spec
