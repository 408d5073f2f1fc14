"""Fixtures of the qref hil tests: the domain in this process's environment, the stack."""
import signal

import pytest
from support.nodes import MADGWICK, NodeProcess


@pytest.fixture
def domain(domain, monkeypatch):
    """Give the test a ROS domain, as this process's ROS_DOMAIN_ID too (qref hil reads it)."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    return domain


@pytest.fixture
def stack(domain, tmp_path):
    """Give a starter of support/madgwick_node.py, which takes its flags; stop it at the end."""
    nodes = []

    def start(*flags: str) -> NodeProcess:
        node = NodeProcess('madgwick', None, domain, tmp_path, args=flags, script=MADGWICK)
        nodes.append(node)
        return node

    yield start
    for node in nodes:
        node.stop(signal.SIGINT)
