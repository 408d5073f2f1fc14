"""
The product's engine: the three processors.

The nodes, ``qref record`` and ``qref run`` all drive them (docs/architecture.md). Arrays or CDR
bytes in, arrays or CDR bytes out; no rclpy.
"""
from qref_ros.stream.processors.emulator import EmulatorBatch, EmulatorCore
from qref_ros.stream.processors.evaluator import EvaluatorCore, Matches
from qref_ros.stream.processors.integrator import IntegratorCore, IntegratorOutput

__all__ = ['EmulatorBatch', 'EmulatorCore', 'EvaluatorCore', 'IntegratorCore',
           'IntegratorOutput', 'Matches']
