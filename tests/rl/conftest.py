"""Shared fixtures of the RL tests: one torch thread, a fixed seed."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread_and_seed():
    # One thread: these tensors are tiny, and with two threads on a 2-core machine
    # that is busy elsewhere OpenMP's spinning makes the learning test 10x slower.
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(previous)
