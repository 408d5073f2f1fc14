"""Test-wide settings: DDS isolated to this host, one ROS domain per test process."""
import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# A domain of its own per test run, so parallel runs on one machine do not see each other.
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

markers = ('flake8', 'linter', 'pep257', 'ros')


def pytest_configure(config) -> None:
    """Register the markers used in this test suite."""
    for marker in markers:
        config.addinivalue_line('markers', marker)
