"""
The ROS environment a live command or a node starts in: its domain, and who else is there.

Fast DDS cannot be asked: given a ROS_DOMAIN_ID whose ports do not fit in 16 bits it logs
"Calculated port number is too high" and ends the process with exit code 1 from inside the
participant's creation, so neither a ``qref`` command nor a node could say what was wrong.
rcl refuses a value that is not a number, in words about parsing arguments.
"""
from __future__ import annotations

from collections import Counter
import os
from typing import List, Mapping, Optional, Sequence, Tuple

from qref_ros.checks import Refusal, refuse

DOMAIN_ID_VARIABLE = 'ROS_DOMAIN_ID'
PORT_BASE = 7400
"""RTPS well-known ports: PORT_BASE + DOMAIN_GAIN*domain (+ offsets) must stay below 65536."""
DOMAIN_GAIN = 250
MAX_DOMAIN_ID = (65535 - PORT_BASE) // DOMAIN_GAIN  # 232
SAFE_DOMAIN_IDS = 101
"""0–101 never overlap Linux's ephemeral ports (the ROS 2 documentation's advice)."""


def domain_id_problem(environ: Optional[Mapping[str, str]] = None) -> Optional[Refusal]:
    """
    Return the refusal of ROS_DOMAIN_ID, or None when it can be used.

    Unset or empty means rcl's default, domain 0. Otherwise it must be a whole number from 0
    to MAX_DOMAIN_ID; blanks around it are allowed, as rcl allows them.
    """
    raw = (os.environ if environ is None else environ).get(DOMAIN_ID_VARIABLE, '')
    text = raw.strip()
    if not text:
        return None
    if text.isascii() and text.isdigit() and int(text) <= MAX_DOMAIN_ID:
        return None
    return refuse(DOMAIN_ID_VARIABLE, raw,
                  f'it must be a whole number from 0 to {MAX_DOMAIN_ID} (DDS port {PORT_BASE} + '
                  f'{DOMAIN_GAIN}*id must stay below 65536; 0-{SAFE_DOMAIN_IDS} never meet the '
                  'ephemeral ports), or unset for 0')


def check_domain_id() -> None:
    """Raise the refusal of ROS_DOMAIN_ID when it cannot be used."""
    problem = domain_id_problem()
    if problem is not None:
        raise problem


PIPELINE_NODES = ('qref_run_probe', 'gyro_emulator', 'attitude_integrator', 'drift_evaluator')
"""The node names of ``qref run`` and ``qref hil`` (the probe is each command's own node)."""
LEASE_WAIT_S = 25.0
"""How long a duplicate found before tact 0 may take to leave: a process that died without
leaving (SIGKILL) stays in the graph until its DDS lease ends, 20 s by default."""


class SharedDomain(RuntimeError):
    """Another pipeline's nodes are in this ROS domain: its messages would mix with ours."""


def duplicates(names_and_namespaces: Sequence[Tuple[str, str]]) -> List[str]:
    """
    Return the pipeline nodes the graph holds more than once, as ``/ns/name xN``.

    One pipeline has each of PIPELINE_NODES once. Two in one namespace of one domain
    subscribe to each other's topics: each integrator integrates both emulators' increments
    and each evaluator records and judges both integrators' estimates.
    """
    counts = Counter((namespace, name) for name, namespace in names_and_namespaces
                     if name in PIPELINE_NODES)
    return sorted(f'{namespace.rstrip("/")}/{name} x{count}'
                  for (namespace, name), count in counts.items() if count > 1)


def shared_domain_line(found: Sequence[str], environ: Optional[Mapping[str, str]] = None
                       ) -> str:
    """Say which domain holds another pipeline and what to do, in one line."""
    env = os.environ if environ is None else environ
    domain = env.get(DOMAIN_ID_VARIABLE, '').strip() or '0'
    scope = env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '') or 'LOCALHOST'
    return (f'another pipeline is in this ROS domain ({DOMAIN_ID_VARIABLE}={domain}, '
            f'discovery {scope}): {", ".join(found)}; its messages would mix with this '
            f"run's, so give each run its own {DOMAIN_ID_VARIABLE}")
