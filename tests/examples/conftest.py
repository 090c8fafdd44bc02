"""Shared fixture of the example tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch


@pytest.fixture(scope="module")
def one_thread() -> Iterator[None]:
    """One intra-op thread for the module, restored afterwards: the suite runs with ``-n 2``
    on 2 shared cores, where the small and mid-sized ops of these tests run several times
    slower with more threads per worker. Use with
    ``pytestmark = pytest.mark.usefixtures("one_thread")``."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
