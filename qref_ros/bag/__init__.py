"""rosbag2-compatible MCAP bags: writing, reading, repairing."""

from .errors import BagError
from .msgdef import message_definition, type_hash
from .qos import qos_yaml, QosProfile
from .reader import BagInfo, iter_messages, read_bag_info, TopicInfo
from .repair import repair_bag, RepairReport
from .scan import ByteRange
from .writer import BagWriter, prepare_directory

__all__ = [
    'BagError', 'BagInfo', 'BagWriter', 'ByteRange', 'QosProfile', 'RepairReport', 'TopicInfo',
    'iter_messages', 'message_definition', 'prepare_directory', 'qos_yaml', 'read_bag_info',
    'repair_bag', 'type_hash',
]
