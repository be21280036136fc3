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


@pytest.fixture
def no_compiler(monkeypatch, tmp_path):
    """An empty build cache for the compiled helpers (``pepcrl_tools.native``) and a
    compiler that always fails; both helpers forget what they loaded, before and after."""
    from pepcrl_tools.sim import fastpath
    from recorders import stepcodec

    cache = tmp_path / "cache"
    monkeypatch.setenv("PEPCRL_FASTPATH_CACHE", str(cache))
    monkeypatch.setenv("CXX", "false")
    loads = (fastpath._load, stepcodec._load)
    for load in loads:
        load.cache_clear()
    yield cache
    for load in loads:
        load.cache_clear()
