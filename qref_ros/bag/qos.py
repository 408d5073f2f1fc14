"""Offered QoS profiles in the rosbag2 version-9 form (YAML sequence, string enums)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from qref_ros.bag.errors import BagError

# rmw's "infinite" duration, as rosbag2 writes it.
INFINITE = {'sec': 9223372036, 'nsec': 854775807}
ALLOWED = {
    'history': ('keep_last', 'keep_all', 'system_default'),
    'reliability': ('reliable', 'best_effort', 'system_default', 'best_available'),
    'durability': ('volatile', 'transient_local', 'system_default', 'best_available'),
}


@dataclass(frozen=True)
class QosProfile:
    """The QoS a publisher offered: the four policies that matter for recording and replay."""

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'

    def __post_init__(self) -> None:
        for policy, allowed in ALLOWED.items():
            value = getattr(self, policy)
            if value not in allowed:
                raise BagError(f'QoS {policy} {value!r} is not one of {", ".join(allowed)}')
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or self.depth < 0:
            raise BagError(f'QoS depth {self.depth!r} is not an integer >= 0')

    def to_dict(self) -> dict[str, Any]:
        """Return the profile as rosbag2 v9 serialises it (all nine keys, in its order)."""
        return {
            'history': self.history,
            'depth': self.depth,
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': dict(INFINITE),
            'lifespan': dict(INFINITE),
            'liveliness': 'automatic',
            'liveliness_lease_duration': dict(INFINITE),
            'avoid_ros_namespace_conventions': False,
        }


def _scalar(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, dict):
        return '{' + ', '.join(f'{k}: {v}' for k, v in value.items()) + '}'
    return str(value)


def qos_yaml(profiles: QosProfile | list[QosProfile]) -> str:
    """Return the ``offered_qos_profiles`` channel-metadata YAML text (a sequence)."""
    if isinstance(profiles, QosProfile):
        profiles = [profiles]
    if not profiles:
        return '[]'
    lines = []
    for profile in profiles:
        for i, (key, value) in enumerate(profile.to_dict().items()):
            lines.append(f'{"- " if i == 0 else "  "}{key}: {_scalar(value)}')
    return '\n'.join(lines)


_ENUMS = {'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all'},
          'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort'},
          'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile'}}
"""rmw's enum values, as rosbag2 wrote them before version 9."""


def offered_profile(offered: dict[str, Any]) -> QosProfile:
    """
    Return the profile a recording offered (a bag's ``offered_qos_profiles`` entry).

    String or integer enums (rosbag2 v9 or older); a missing or unknown policy takes the
    default rosbag2 plays with, ``QoS(10)``: keep last 10, reliable, volatile.
    """
    values: dict[str, Any] = {}
    for policy, names in _ENUMS.items():
        value = offered.get(policy)
        value = names.get(value, value) if isinstance(value, int) else value
        if value in ALLOWED[policy]:
            values[policy] = value
    depth = offered.get('depth')
    if isinstance(depth, int) and not isinstance(depth, bool) and depth > 0:
        values['depth'] = depth
    return QosProfile(**values)
