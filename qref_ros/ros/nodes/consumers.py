"""
attitude_integrator and drift_evaluator composed in one process (one executor).

``qref run`` starts this instead of two processes: their message ping-pong then stays inside
one process, and the machine's two cores are left to two processes (this one and the
emulator) instead of three competing for them. Each node reads its own section of the
``--params-file`` by its name; both stay runnable alone.
"""
from __future__ import annotations

from typing import List, Optional

from qref_ros.ros.nodes.attitude_integrator import AttitudeIntegrator
from qref_ros.ros.nodes.common import run_nodes
from qref_ros.ros.nodes.drift_evaluator import DriftEvaluator


def main(args: Optional[List[str]] = None) -> int:
    """Entry point: the integrator and the evaluator until SIGINT (or the bag fails)."""
    return run_nodes('consumers', [AttitudeIntegrator, DriftEvaluator], args,
                     lambda nodes: any(getattr(n, 'finished', False) for n in nodes))


if __name__ == '__main__':
    raise SystemExit(main())
