"""``python -m qref_ros``: the ``qref`` command line."""
import sys

from qref_ros.cli.main import main

sys.exit(main())
