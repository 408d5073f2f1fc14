"""ament_pep257 over the package's Python sources."""
from pathlib import Path

from ament_pep257.main import main
import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCES = [str(ROOT / name) for name in ('qref_ros', 'test', 'benchmarks', 'launch')
           if (ROOT / name).exists()]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257() -> None:
    rc = main(argv=SOURCES)
    assert rc == 0, 'Found code style errors / warnings'
