"""Shared fixtures."""

from __future__ import annotations

import pytest
import torch

from tests.helpers import DEVICES


@pytest.fixture(params=DEVICES)
def device(request: pytest.FixtureRequest) -> torch.device:
    return torch.device(request.param)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--update-expected",
        action="store_true",
        help="rewrite the recorded trajectories of tests/vo/test_trajectory_regression.py",
    )
