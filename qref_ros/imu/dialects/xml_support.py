"""XML helpers of the SDF/URDF dialects (Gazebo's ``<sensor>``, rotors' ``<plugin>``)."""
from __future__ import annotations

from typing import List, Optional
from xml.etree import ElementTree

from qref_ros.imu.dialects.base import number, Where


def local(tag: str) -> str:
    """Return an element's name without its XML namespace (``{…xacro}macro`` → ``macro``)."""
    return tag.rsplit('}', 1)[-1]


def children(element: ElementTree.Element) -> List[ElementTree.Element]:
    """Return the child elements (comments are not kept by the parser)."""
    return list(element)


def child(element: ElementTree.Element, name: str) -> Optional[ElementTree.Element]:
    """Return the first child called ``name``."""
    for item in element:
        if local(item.tag) == name:
            return item
    return None


def value(where: Where, key: str, element: ElementTree.Element, unit: str,
          low: Optional[float] = 0.0, positive: bool = False) -> float:
    """Return an element's text as a number (SDF writes doubles as text)."""
    raw = (element.text or '').strip()
    if '${' in raw or '$(' in raw:
        raise where.refuse(key, raw, 'must be a number: xacro expressions are not evaluated '
                           'here (run xacro on the file first)')
    try:
        parsed = float(raw)
    except ValueError:
        raise where.refuse(key, raw, f'must be a number ({unit})') from None
    return number(where, key, parsed, unit, low=low, positive=positive)
