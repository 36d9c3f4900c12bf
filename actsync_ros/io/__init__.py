"""Readers and writers around the engine: RoboMimic HDF5, raw robosuite demos, ROS bags/MCAP."""
from .atomic import atomic_output, refuse_same_file, sha256_of
from .errors import ReaderError, WriterError
from .load import FORMATS, apply_session_map, detect_format, load
from .robomimic import (DemoRecord, demos_from_corpus, read_robomimic, write_demos,
                        write_relabelled)

__all__ = ["DemoRecord", "FORMATS", "demos_from_corpus", "write_demos", "ReaderError",
           "WriterError", "apply_session_map", "atomic_output",
           "detect_format", "load", "read_robomimic", "refuse_same_file", "sha256_of",
           "write_relabelled"]
