"""Tests of qref_ros.cli: the qref command line."""
