"""Tests of qref_ros.runs: qref record, qref run and qref hil end to end."""
