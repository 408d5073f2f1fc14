"""``qref play BAG``: a rosbag2 MCAP bag published again in real time (qref_ros.runs.play)."""
from __future__ import annotations

import argparse
from typing import Any

from qref_ros.cli.settings import number, positive

RESTAMP_HELP = ('now (default): every header stamp moves by one offset, the first message '
                'stamped at its publication, the same offset on every topic; keep: the '
                'recorded stamps')


def _offset(text: str) -> float:
    value = number(text)
    if not value >= 0.0 or value == float('inf'):
        raise argparse.ArgumentTypeError(f'{text!r} is not allowed: must be a finite number '
                                         '>= 0 s')
    return value


def register(commands: Any) -> None:
    """Add ``qref play`` to the ``qref`` parser."""
    from qref_ros.bag.playback import MESSAGE_ORDERS

    play = commands.add_parser('play', help='publish a rosbag2 MCAP bag again in real time')
    play.add_argument('bag', help='a bag directory or an .mcap file (ours or any other)')
    play.add_argument('--rate', type=positive, default=1.0, metavar='F',
                      help='model seconds per wall second, 0.001 to 1000 (default 1)')
    play.add_argument('--restamp', choices=('now', 'keep'), default='now', help=RESTAMP_HELP)
    play.add_argument('--clock', action='store_true', help='also publish /clock (the '
                      'restamped time of each event)')
    play.add_argument('--loop', action='store_true', help='start again after the last message')
    play.add_argument('--topics', nargs='+', metavar='T', help='play only these topics')
    play.add_argument('--start-offset', type=_offset, default=0.0, metavar='S',
                      help='start S seconds into the bag (default 0)')
    play.add_argument('--message-order', choices=MESSAGE_ORDERS, default=MESSAGE_ORDERS[0],
                      help='by the received (log) time, default, or the sent (publish) time')
    play.add_argument('--start-on', choices=('subscriber', 'now'), default='subscriber',
                      help='subscriber (default): once a subscription on a played topic is '
                      'matched, half a second for discovery; now: at once')
    play.add_argument('--report', metavar='FILE', help='write the JSON report here')
    play.set_defaults(handler=play_command)


def play_command(args: argparse.Namespace) -> int:
    """Play the bag; 0 when it was played to its end."""
    from qref_ros.runs.play import play_bag, PlayOptions, refusal_labels

    return play_bag(PlayOptions(
        bag=args.bag, rate_factor=args.rate, restamp=args.restamp, publish_clock=args.clock,
        loop=args.loop, topics=tuple(args.topics or ()), start_offset=args.start_offset,
        message_order=args.message_order, start_on=args.start_on,
        report_file=args.report or '', labels=refusal_labels()))
