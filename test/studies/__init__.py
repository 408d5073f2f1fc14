"""Tests of qref_ros.studies: figures, sweeps and the worst case."""
