"""
The integer codes the compiled kernels switch on: tact forms, model formulas, error frames.

A leaf: the algorithm and model registries, the drift module and the kernels all read these,
so the kernels need none of them and no import circle forms.
"""
from __future__ import annotations

from typing import Dict, Tuple

KIND_FIRST = 0
KIND_SECOND = 1
KIND_THIRD = 2
KIND_EXP = 3
"""Tact-quaternion forms of core.algorithms."""

KERNEL_ARRAY = 0
KERNEL_PRECESSION = 1
KERNEL_THREE_FREQUENCY = 2
KERNEL_CONING = 3
"""Model samplers of core._kernels: given arrays, or a model formula."""

FRAMES: Tuple[str, ...] = ('inertial', 'body')
FRAME_CODES: Dict[str, int] = {'inertial': 0, 'body': 1}
"""Error frame → its code in the compiled kernels."""
