"""``python -m qref_ros``: the ``qref`` command line."""
import sys

from qref_ros.cli import main

sys.exit(main())
