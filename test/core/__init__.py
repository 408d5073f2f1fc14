"""Tests of qref_ros.core: models, algorithms, drift, the offline experiment, the kernels."""
