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

DDS stays on this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST). Every test process holds a
ROS domain of its own (support.domains), which tests without a ``domain`` fixture share; a
test that starts nodes takes a fresh one (the ``domain`` and ``graph`` fixtures).
"""
import os
import subprocess

import pytest
from support import domains, parallel

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = str(domains.claim())
"""This process's domain, held until it exits: for the tests that take no domain fixture."""

markers = ('flake8', 'linter', 'pep257', 'ros')


def pytest_configure(config) -> None:
    """Register the markers used in this test suite."""
    for marker in markers:
        config.addinivalue_line('markers', marker)
    parallel.register(config)


@pytest.fixture
def domain():
    """Give the test a ROS domain no other running test has (support.domains)."""
    with domains.claimed() as number:
        yield number


@pytest.fixture
def graph(domain, tmp_path):
    """Domain, probe and node processes that are killed at the end whatever happened."""
    from support.nodes import NodeProcess
    from support.probe import Probe

    probe = Probe(domain)
    nodes = []

    def start(name, params, **options):
        node = NodeProcess(name, params, domain, tmp_path, **options)
        nodes.append(node)
        return node

    yield domain, probe, start
    for node in nodes:
        node.stop()
    probe.close()


@pytest.fixture
def tiny_dir(tmp_path):
    """Mount a 200 kB tmpfs (needs root); skip the test where that is not possible."""
    path = tmp_path / 'tiny'
    path.mkdir()
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=200k', 'tmpfs', str(path)],
                             capture_output=True)
    if mounted.returncode != 0:
        pytest.skip('cannot mount a tmpfs here (not root); the RLIMIT_FSIZE case covers it')
    yield path
    subprocess.run(['umount', '-l', str(path)], capture_output=True)
