"""Distributed tuning against a real PostgreSQL server (``SCARA_PDM_TEST_POSTGRES_URL``):
two workers on one study, and a worker killed by SIGKILL."""

from __future__ import annotations

import os
import uuid

import pytest
from model_fixtures import (  # noqa: F401
    check_sigkill_worker,
    check_two_workers,
    one_torch_thread,
    synthetic_dataset,
)

pytestmark = pytest.mark.postgres

URL = os.environ.get("SCARA_PDM_TEST_POSTGRES_URL")
needs_server = pytest.mark.skipif(
    not URL,
    reason="SCARA_PDM_TEST_POSTGRES_URL is not set: no PostgreSQL server to test against "
    "(e.g. postgresql://user:password@127.0.0.1:5432/scara_pdm_test)",
)


@pytest.fixture
def data_file(tmp_path):
    path = tmp_path / "syn.npz"
    synthetic_dataset(samples_per_state=120).save(path)
    return path


@needs_server
def test_two_workers_share_a_postgres_study(tmp_path, data_file) -> None:
    check_two_workers(URL, f"pg-two-{uuid.uuid4().hex[:12]}", data_file, tmp_path)


@needs_server
def test_sigkilled_worker_on_postgres(tmp_path) -> None:
    data = tmp_path / "big.npz"
    synthetic_dataset(samples_per_state=800).save(data)
    check_sigkill_worker(URL, f"pg-kill-{uuid.uuid4().hex[:12]}", data, tmp_path)
