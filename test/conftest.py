"""
The test suite's layout and the settings every test shares.

The folders mirror the package: test/core, imu, stream, bag, studies, ros, runs and cli test
qref_ros/<the same name>; test/system holds the whole-pipeline tests that cross the layers
(faults, real time, bad input everywhere) and test/package the checks of the package as a
whole (flake8, pep257, the layers, colcon, the dependencies, a pip install). test/support is
the one package of helpers (no tests): node processes, the probe node, ROS domains, bags.

Each test folder is a package (an ``__init__.py``), so test modules are imported by their
folder (``core.test_models``) and two of one name in different folders cannot clash. test/
itself is not a package: pytest puts it first on sys.path, which makes ``support``
importable from every test.

DDS stays on this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); one ROS domain per test
process for the tests that do not ask for one of their own.
"""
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
    from support.nodes import new_domain, NodeProcess, Probe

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
