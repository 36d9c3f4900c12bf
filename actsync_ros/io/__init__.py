"""Readers and writers around the engine: RoboMimic HDF5, raw robosuite demos, ROS bags/MCAP."""
from .atomic import atomic_output, refuse_same_file, sha256_of
from .errors import ReaderError, WriterError
from .load import FORMATS, apply_session_map, detect_format, load
from .robomimic import read_robomimic, write_relabelled

__all__ = ["FORMATS", "ReaderError", "WriterError", "apply_session_map", "atomic_output",
           "detect_format", "load", "read_robomimic", "refuse_same_file", "sha256_of",
           "write_relabelled"]
