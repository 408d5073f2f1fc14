"""
bag_player: a rosbag2 MCAP bag (ours or any other) published again in real time.

Paced by the emulator's publishing thread (ros.nodes.realtime.PacedLoop: an absolute
schedule, sleeps with a 1 ns slack, optional SCHED_FIFO priority, the lateness of every
event); the events and their restamping are ros.nodes.player_support's. Each topic is
published under its recorded name and type with the QoS its recording offered. A damaged
bag plays what is readable; what is not is logged at start. ``qref play`` runs this node
in its own process; ``qref hil --play`` starts it as the emulator is started.
"""
from __future__ import annotations

import time
from typing import Any, Dict, List, Optional

from qref_ros.bag.description import bag_description
from qref_ros.bag.playback import MESSAGE_ORDERS, play_plan, PlayPlan
from qref_ros.checks import Refusal
from qref_ros.ros import topics as names
from qref_ros.ros.nodes.common import LATCHED, message_class, run_node, write_report
from qref_ros.ros.nodes.parameters import configuration_line, declare, Spec
from qref_ros.ros.nodes.player_support import BagEvents, rclpy_qos, restamper
from qref_ros.ros.nodes.realtime import PacedLoop, REALTIME_SPECS
from qref_ros.stream.pacing import START_POLICIES, StartPolicy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

ALL = '*'
SPECS: List[Spec] = [
    Spec('input_bag', '', 'the bag to play: a bag directory or an .mcap file'),
    Spec('topics', [ALL], 'topics to play, absolute or relative names (* = every topic)'),
    Spec('restamp', 'now', 'now: move every stamp by one offset, the first message stamped at '
         'its publication; keep: the recorded stamps', choices=('now', 'keep')),
    Spec('message_order', MESSAGE_ORDERS[0], 'play by the received (log) or the sent '
         '(publish) time', choices=MESSAGE_ORDERS),
    Spec('start_offset', 0.0, 's into the bag to start from', low=0.0),
    Spec('loop', False, 'start again after the last message'),
    Spec('publish_clock', False, 'publish /clock at each event (the restamped time)'),
    Spec('start_on', START_POLICIES[0], 'subscriber (a subscription on a played topic), '
         'min_subscribers (on /imu/data_raw, /imu/delta_angle, /truth/orientation) or now',
         choices=START_POLICIES),
    Spec('min_subscribers', [1, 1, 1], 'start_on=min_subscribers: subscriptions to wait for'),
    *REALTIME_SPECS,
    Spec('report_file', '', 'write the closing report (JSON: played counts, lateness) here'),
]
GATED = ('/imu/data_raw', '/imu/delta_angle', '/truth/orientation')


class BagPlayer(Node):
    """Publishes a bag's messages at their times, restamped."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('qref_player', **kwargs)
        self.values: Dict[str, Any] = declare(self, SPECS, on_change=self._on_change)
        v = self.values
        chosen = [] if v['topics'] == [ALL] else v['topics']
        try:
            self.plan: PlayPlan = play_plan(v['input_bag'], chosen)
        except Refusal as refused:
            raise refused.named({'bag': 'input_bag', '--topics': 'topics'}) from None
        self.policy = StartPolicy(v['start_on'], tuple(v['min_subscribers']))
        self._met_since: Optional[float] = None
        self.pubs: Dict[str, Any] = {}
        restampers = {}
        for topic in self.plan.topics:
            try:
                kind = message_class(topic.msgtype)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warn(f'{topic.name}: type {topic.msgtype} is not installed; '
                                       'not played')
                continue
            self.pubs[topic.name] = self.create_publisher(kind, topic.name, rclpy_qos(topic.qos))
            restampers[topic.name] = restamper(kind)
        if not self.pubs:
            raise ValueError(f'input_bag = {v["input_bag"]!r}: no topic of it can be played '
                             '(their types are not installed)')
        for line in self.plan.skipped:
            self.get_logger().warn(f'damaged bag, skipped: {line}')
        description = bag_description(v['input_bag'])
        self.description_pub = (self.create_publisher(String, names.EMULATOR_DESCRIPTION,
                                                      LATCHED) if description else None)
        self.clock_pub = (self.create_publisher(Clock, names.CLOCK, QoSProfile(depth=10))
                          if v['publish_clock'] else None)
        self.source = BagEvents(
            v['input_bag'], self.plan, {t: p.publish for t, p in self.pubs.items()}, restampers,
            restamp=v['restamp'] == 'now', message_order=v['message_order'],
            start_offset_ns=round(v['start_offset'] * 1e9), loop=v['loop'], ready=self._ready,
            publish_clock=self.clock_pub.publish if self.clock_pub else None,
            description=description,
            publish_description=(lambda text: self.description_pub.publish(String(data=text)))
            if self.description_pub else None)
        self.loop = PacedLoop(self.source, rate_factor=v['rate_factor'],
                              spin_before_s=v['spin_before'], priority=v['realtime_priority'],
                              lateness_file=v['lateness_file'], warn=self.get_logger().warn)
        self.get_logger().info('configuration: ' + configuration_line(v, [
            'input_bag', 'restamp', 'message_order', 'rate_factor', 'start_offset', 'loop',
            'start_on']) + f', {len(self.pubs)} topics')

    def _on_change(self, updates: Dict[str, Any]) -> None:
        if 'rate_factor' in updates:
            self.loop.rate_factor, self.loop.rate_changed = updates['rate_factor'], True

    def _ready(self) -> bool:
        """Whether the first event may go: ``start_on`` met for the settling time."""
        counts = {t: p.get_subscription_count() for t, p in self.pubs.items()}
        if self.policy.start_on == 'min_subscribers':
            met = not self.policy.waiting_for(tuple(counts.get(t, 0) for t in GATED))
        else:
            met = self.policy.start_on == 'now' or sum(counts.values()) > 0
        now = time.monotonic()
        self._met_since = (self._met_since or now) if met else None
        return self._met_since is not None and now - self._met_since >= self.policy.settle_s

    @property
    def finished(self) -> bool:
        """Whether the bag was played to its end (or publishing failed)."""
        return self.loop.finished

    @property
    def exit_code(self) -> int:
        """Return 1 when publishing failed."""
        return 1 if self.loop.error else 0

    def report(self) -> Dict[str, Any]:
        """Return what was played: per topic, events, loops, the restamp offset, the lateness."""
        source = self.source
        return {'bag': self.values['input_bag'], 'played': dict(source.played),
                'events': source.events, 'loops': source.loops,
                'restamp_offset_ns': source.offset_ns, 'finished': self.loop.finished,
                'skipped': list(self.plan.skipped), 'scheduling': self.loop.scheduling,
                'lateness': self.loop.lateness.summary() if self.loop.lateness else {}}

    def close(self) -> None:
        """Stop publishing, report, let reliable subscribers acknowledge the tail."""
        self.loop.stop()
        if self.loop.error:
            self.get_logger().error(self.loop.error)
        write_report(self.values['report_file'], self.report())
        lateness = self.loop.lateness
        if lateness is not None and lateness.count:
            print(f'qref play: {lateness.line(self.loop.scheduling, "events")}', flush=True)
        played = sum(self.source.played.values())
        loops = f', {self.source.loops} loops' if self.source.loops else ''
        print(f'qref play: played {played} messages of {len(self.pubs)} topics in '
              f'{self.source.events} events{loops}', flush=True)
        if self.context.ok():
            for pub in self.pubs.values():
                pub.wait_for_all_acked(Duration(seconds=2))

    def destroy_node(self) -> None:
        """Stop the publishing thread first: it must not publish on destroyed publishers."""
        self.loop.stop()
        super().destroy_node()


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of the ``bag_player`` node (``qref play`` runs it in its own process)."""
    return run_node('bag_player', BagPlayer, args, lambda node: node.finished)


if __name__ == '__main__':
    raise SystemExit(main())
