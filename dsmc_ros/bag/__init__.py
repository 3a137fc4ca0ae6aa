"""rosbag2 bags (MCAP or SQLite 3) with rosbags, no rclpy: types, writer, reader, repair.

The public API is re-exported here: `BagWriter`, `read_bag`, `read_raw`, `iter_bag`,
`iter_raw`, `message_counts`, `topic_types`, `header_stamp_ns`, `repair`, the errors,
`error_text` and `cyclic_gc_paused`.
"""
from .layout import (
    BAG_VERSION, BagError, BagRecord, BagWriteError, error_text, IncompleteBagError,
    METADATA_FILE, RawRecord, RepairReport, STORAGE_FILE_SUFFIXES, STORAGE_MCAP,
    STORAGE_PLUGINS, STORAGE_SQLITE3, TIMESTAMP_KEY, TIMESTAMP_MEANING)
from .msgtypes import add_message_types, find_message_definition, make_typestore
from .msgtypes import message_search_dirs
from .reader import (
    cyclic_gc_paused, header_stamp_ns, header_stamps_ns, iter_bag, iter_raw, message_counts,
    read_bag, read_raw, topic_types)
from .repair import repair
from .writer import BagWriter

__all__ = [
    'BAG_VERSION', 'BagError', 'BagRecord', 'BagWriteError', 'BagWriter', 'IncompleteBagError',
    'METADATA_FILE', 'RawRecord', 'RepairReport', 'STORAGE_FILE_SUFFIXES', 'STORAGE_MCAP',
    'STORAGE_PLUGINS', 'STORAGE_SQLITE3', 'TIMESTAMP_KEY', 'TIMESTAMP_MEANING',
    'add_message_types', 'cyclic_gc_paused', 'error_text', 'find_message_definition',
    'header_stamp_ns', 'header_stamps_ns',
    'iter_bag', 'iter_raw', 'make_typestore', 'message_counts', 'message_search_dirs',
    'read_bag', 'read_raw', 'repair', 'topic_types',
]
