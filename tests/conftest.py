"""Fixtures shared across the test folders."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture
def one_torch_thread():
    """One torch thread and a fixed seed for the test.

    One thread: the tensors of the network and PPO tests are tiny, and with two threads
    on a 2-core machine that is busy elsewhere OpenMP's spinning makes the learning test
    10x slower.
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(previous)
