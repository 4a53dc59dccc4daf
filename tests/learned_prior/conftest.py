"""Fixtures shared by the learned-prior tests."""
import pytest
import torch

from plant.skin_layout import load_layout


@pytest.fixture(autouse=True)
def one_torch_thread():
    """One intra-op thread: on a shared 2-core machine two threads spin against other
    processes and small ops get 10-30x slower."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def layout():
    return load_layout("paper-384")
