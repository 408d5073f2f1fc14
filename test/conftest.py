"""Test-wide settings: DDS isolated to this host, one ROS domain per test process."""
import os

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# A domain of its own per test run, so parallel runs on one machine do not see each other.
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

markers = ('flake8', 'linter', 'pep257', 'ros')


def pytest_configure(config) -> None:
    """Register the markers used in this test suite."""
    for marker in markers:
        config.addinivalue_line('markers', marker)


@pytest.fixture
def graph(tmp_path):
    """Domain, probe and node processes that are killed at the end whatever happened."""
    from test_faults_support import new_domain, NodeProcess, Probe

    domain = new_domain()
    probe = Probe(domain)
    nodes = []

    def start(name, params, **popen):
        node = NodeProcess(name, params, domain, tmp_path, **popen)
        nodes.append(node)
        return node

    yield domain, probe, start
    for node in nodes:
        node.stop()
    probe.close()
