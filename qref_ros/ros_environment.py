"""
The ROS environment a live command or a node starts in, checked before DDS is touched.

Fast DDS cannot be asked: given a ROS_DOMAIN_ID whose ports do not fit in 16 bits it logs
"Calculated port number is too high" and ends the process with exit code 1 from inside the
participant's creation, so neither a ``qref`` command nor a node could say what was wrong.
rcl refuses a value that is not a number, in words about parsing arguments.
"""
from __future__ import annotations

import os
from typing import Mapping, Optional

DOMAIN_ID_VARIABLE = 'ROS_DOMAIN_ID'
PORT_BASE = 7400
"""RTPS well-known ports: PORT_BASE + DOMAIN_GAIN*domain (+ offsets) must stay below 65536."""
DOMAIN_GAIN = 250
MAX_DOMAIN_ID = (65535 - PORT_BASE) // DOMAIN_GAIN  # 232
SAFE_DOMAIN_IDS = 101
"""0–101 never overlap Linux's ephemeral ports (the ROS 2 documentation's advice)."""


def domain_id_problem(environ: Optional[Mapping[str, str]] = None) -> Optional[str]:
    """
    Return one line saying why ROS_DOMAIN_ID cannot be used, or None when it can.

    Unset or empty means rcl's default, domain 0. Otherwise it must be a whole number from 0
    to MAX_DOMAIN_ID; blanks around it are allowed, as rcl allows them.
    """
    raw = (os.environ if environ is None else environ).get(DOMAIN_ID_VARIABLE, '')
    text = raw.strip()
    if not text:
        return None
    if text.isascii() and text.isdigit() and int(text) <= MAX_DOMAIN_ID:
        return None
    return (f'{DOMAIN_ID_VARIABLE} = {raw!r} is not allowed: it must be a whole number from 0 '
            f'to {MAX_DOMAIN_ID} (DDS port {PORT_BASE} + {DOMAIN_GAIN}*id must stay below '
            f'65536; 0-{SAFE_DOMAIN_IDS} never meet the ephemeral ports), or unset for 0')


def check_domain_id() -> None:
    """Raise ValueError (the one-line refusal) when ROS_DOMAIN_ID cannot be used."""
    problem = domain_id_problem()
    if problem is not None:
        raise ValueError(problem)
