"""
Helpers the tests share (no tests here): node processes, the probe node, ROS domains, bags.

``ROOT`` is the checkout (the folder holding qref_ros/ and test/).
"""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
