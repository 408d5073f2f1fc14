"""Tests of qref_ros.ros: the nodes in one process and as processes, launch, DDS set-up."""
