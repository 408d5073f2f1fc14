"""Tests of qref_ros.stream: the processors of the nodes, without DDS."""
