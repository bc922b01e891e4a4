"""One torch thread per test: on a shared 2-core machine, two OpenMP threads spin against other
processes and run small matmuls tens of times slower."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
