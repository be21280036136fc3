"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture
def one_torch_thread():
    """torch on one intra-op thread for the test (restored after): the networks are small,
    and a module that uses it (``pytestmark = pytest.mark.usefixtures(...)``) gets the same
    float results whatever the machine's core count."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
