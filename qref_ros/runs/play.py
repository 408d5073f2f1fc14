"""
``qref play``: a rosbag2 MCAP bag published again in real time, restamped.

Everything is checked before anything starts (the bag and its topics, each value by the
player node's own parameter table, ROS_DOMAIN_ID, the report file): bad input is one line and
exit code 2. Then the bag_player node runs in this process (ros.nodes.bag_player) until the
bag is played, or until SIGINT or SIGTERM, which stop it cleanly: the publishing thread stops,
the reliable subscribers acknowledge what went out, and the line says what was played.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Sequence

from qref_ros.ros.environment import check_domain_id
from qref_ros.runs.processes import REALTIME_PRIORITY
from qref_ros.signals import Interrupted, noted


@dataclass(frozen=True)
class PlayOptions:
    """How ``qref play`` plays a bag (the player node's parameters, as the user gave them)."""

    bag: str
    rate_factor: float = 1.0
    restamp: str = 'now'
    publish_clock: bool = False
    loop: bool = False
    topics: Sequence[str] = ()
    start_offset: float = 0.0
    message_order: str = 'received'
    start_on: str = 'subscriber'
    report_file: str = ''
    realtime_priority: int = REALTIME_PRIORITY
    labels: Dict[str, str] = field(default_factory=dict)
    """Node parameter → how the user spelled it (``rate_factor`` → ``--rate``)."""

    def parameters(self) -> Dict[str, Any]:
        """Return the bag_player node's parameters."""
        return {'input_bag': self.bag, 'rate_factor': float(self.rate_factor),
                'restamp': self.restamp, 'publish_clock': self.publish_clock,
                'loop': self.loop, 'topics': list(self.topics) or ['*'],
                'start_offset': float(self.start_offset), 'message_order': self.message_order,
                'start_on': self.start_on, 'report_file': self.report_file,
                'realtime_priority': self.realtime_priority}


def check(options: PlayOptions) -> None:
    """Refuse, before anything starts, what the player would refuse (a Refusal, a BagError)."""
    from qref_ros.bag.playback import play_plan
    from qref_ros.ros.nodes.bag_player import SPECS
    from qref_ros.ros.nodes.parameters import start_checks

    table = {spec.name: spec for spec in SPECS}
    params = options.parameters()
    for name, value in params.items():
        refused = table[name].check(value)
        if refused:
            raise refused.named(options.labels)
    refused = start_checks({'report_file': options.report_file})
    if refused:
        raise refused.named(options.labels)
    check_domain_id()
    play_plan(options.bag, list(options.topics))


def play_bag(options: PlayOptions) -> int:
    """Play the bag as ``qref play`` describes; return the exit code (Interrupted on a signal)."""
    from qref_ros.ros.nodes.bag_player import BagPlayer
    from qref_ros.ros.nodes.common import run_node
    from rclpy.parameter import Parameter

    check(options)
    overrides = [Parameter(name, value=value) for name, value in options.parameters().items()]
    players: List[BagPlayer] = []

    def player() -> BagPlayer:
        players.append(BagPlayer(parameter_overrides=overrides))
        return players[-1]

    with noted() as signals:
        code = run_node('qref play', player, ['qref'], lambda node: node.finished, signals)
    if signals:
        played = players[0].source.played if players else {}
        raise Interrupted(signals[0], f'played {sum(played.values())} messages before it')
    return code


def refusal_labels() -> Dict[str, str]:
    """Return the ``qref play`` option of each player parameter."""
    return {'rate_factor': '--rate', 'restamp': '--restamp', 'publish_clock': '--clock',
            'loop': '--loop', 'topics': '--topics', 'start_offset': '--start-offset',
            'message_order': '--message-order', 'start_on': '--start-on',
            'report_file': '--report', 'input_bag': 'bag'}
