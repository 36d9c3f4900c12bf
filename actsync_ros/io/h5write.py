"""HDF5 outputs built in memory and written to disk in one atomic step.

HDF5 writes lazily and reports a failed write (a full disk, a file size limit) from inside
object deallocation, where the error is printed and ignored and the library can crash while
closing. So the file is assembled with the in-memory ``core`` driver, and only its finished
image is written, by plain Python file I/O, to a temporary file that is then renamed over the
target: a full disk is one ``OSError`` and the temporary file is removed. The cost is memory
of about twice the output's size while it is written.
"""
from __future__ import annotations

import contextlib
import itertools
import os
from collections.abc import Iterator
from pathlib import Path

import h5py

from .atomic import atomic_output, write_bytes
from .errors import WriterError
from .interrupt import raise_if_interrupted

__all__ = ["hdf5_output"]

_BLOCK = 1 << 22  # the in-memory file grows in steps of 4 MiB
_NAMES = itertools.count()


@contextlib.contextmanager
def hdf5_output(dst: Path) -> Iterator[h5py.File]:
    """Yield a new, empty in-memory HDF5 file; when the block ends without an error it
    becomes ``dst`` atomically. A failed write raises ``WriterError`` and leaves nothing."""
    dst = Path(dst)
    name = f"actsync-{os.getpid()}-{next(_NAMES)}-{dst.name}"
    f = h5py.File(name, "w", driver="core", backing_store=False, block_size=_BLOCK)
    try:
        yield f
        raise_if_interrupted()
        f.flush()
        image = f.id.get_file_image()
    finally:
        f.close()
    try:
        with atomic_output(dst) as tmp:
            write_bytes(tmp, image)
    except OSError as err:
        raise WriterError(f"{dst}: could not write ({err.strerror or err}); nothing was "
                          f"written") from err
