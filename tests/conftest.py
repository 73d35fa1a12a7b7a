"""Fixtures shared by several test modules."""
import pytest
import zenoh

from nodes.node import zenoh_config
from nodes.probe import free_port


@pytest.fixture
def router():
    """A Zenoh router session on a free loopback port; yields the endpoint nodes connect to."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    r = zenoh.open(zenoh_config(None, [], [ep], "router"))
    yield ep
    r.close()
