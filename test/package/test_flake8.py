"""ament_flake8 over the package's Python sources (99 columns, ament's rule set)."""
from pathlib import Path

from ament_flake8.main import main_with_errors
import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCES = [str(ROOT / name) for name in ('qref_ros', 'test', 'benchmarks', 'launch', 'setup.py')
           if (ROOT / name).exists()]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8() -> None:
    rc, errors = main_with_errors(argv=SOURCES)
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
