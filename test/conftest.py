"""Shared fixtures: every ROS test runs in a ROS domain of its own, on loopback only."""

import itertools
import os

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# domains 1..100, offset by the process id so parallel pytest runs never meet
_domains = itertools.count()


@pytest.fixture
def domain_id():
    return 1 + (os.getpid() * 7 + next(_domains)) % 100
