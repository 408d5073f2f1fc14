"""Tests of qref_ros.bag: writing, reading, damage and repair of MCAP bags."""
