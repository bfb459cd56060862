"""An autouse fixture for test folders that run small torch models: import it into their conftest."""

import pytest
import torch


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Small models on a shared 2-core machine: one thread avoids oversubscription stalls (~5x here)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
