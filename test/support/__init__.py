"""
Helpers the tests share (no tests here).

``nodes``: node processes and ``python -m qref_ros`` commands; ``probe``: the tests' own rclpy
node; ``domains``: a ROS domain per test; ``bags``: reading bags back and damaging them;
``rotations``: rotation matrices written out; ``madgwick_node.py``: an outside attitude
stack for the HIL tests. ``ROOT`` is the checkout (the folder holding qref_ros/ and test/).
"""
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parents[2]
PYTHON = sys.executable
FIG3 = {'model': 'precession', 'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
"""Paper figure 3's model as node parameters."""
