"""rosbag2-compatible MCAP bags: writing, reading, repairing."""

from qref_ros.bag.errors import BagError
from qref_ros.bag.msgdef import message_definition, type_hash
from qref_ros.bag.qos import qos_yaml, QosProfile
from qref_ros.bag.reader import BagInfo, iter_messages, read_bag_info, TopicInfo
from qref_ros.bag.recovery.repair import repair_bag, RepairReport
from qref_ros.bag.recovery.scan import ByteRange
from qref_ros.bag.writer import BagWriter, prepare_directory

__all__ = [
    'BagError', 'BagInfo', 'BagWriter', 'ByteRange', 'QosProfile', 'RepairReport', 'TopicInfo',
    'iter_messages', 'message_definition', 'prepare_directory', 'qos_yaml', 'read_bag_info',
    'repair_bag', 'type_hash',
]
