"""Every test here runs on one torch thread with a fixed seed (``tests/conftest.py``)."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _one_thread_and_seed(one_torch_thread):
    yield
