"""Fixtures of the exported-runtime tests: one network with varied exits, one thread for tiny graphs."""

import pytest
import torch
from tests.export.export_nets import varied_exit_net


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread():
    """Tiny networks: threads only add synchronisation (milliseconds per op on a loaded machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def net():
    return varied_exit_net()
