"""One HDF5 object at a time, checked before use: the file, a link, a group or dataset, an
array's dtype, shape and size, an attribute. A damaged or malformed object is a `ReaderError`
naming it and what was expected, never an h5py or numpy exception. h5py reports a damaged file
with OSError, RuntimeError, KeyError, ValueError or TypeError, depending on which HDF5 call met
it; those are caught only around the h5py calls themselves.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from .errors import ReaderError

__all__ = ["open_hdf5", "member", "has_member", "members", "numeric_array", "read_attr",
           "attr_text", "check_tree"]

#: what h5py raises when the HDF5 library meets a damaged or unsupported object
_H5_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError)
#: an array may claim at most this many bytes beyond 1000x the file's size (a damaged header
#: can claim terabytes; real datasets compress far less than 1000x)
_SLACK_BYTES = 64 << 20


# --- one object -------------------------------------------------------------------------------

def _why(err: BaseException) -> str:
    text = str(err).splitlines()[0] if str(err) else ""
    return f"{type(err).__name__}: {text}"[:160] if text else type(err).__name__


def open_hdf5(path: Path) -> h5py.File:
    """Open an HDF5 file for reading; only regular files (a FIFO or device would block)."""
    path = Path(path)
    if not path.exists():
        raise ReaderError(f"{path}: no such file")
    if path.is_dir():
        raise ReaderError(f"{path}: is a directory, not an HDF5 file")
    if not path.is_file():
        raise ReaderError(f"{path}: not a regular file (a FIFO or device?); give an HDF5 file")
    try:
        return h5py.File(path, "r")
    except _H5_ERRORS as err:
        raise ReaderError(f"{path}: not a readable HDF5 file ({_why(err)})") from err


def members(group: h5py.Group, where: str) -> list[str]:
    """The names in a group. A name that is not UTF-8 text (h5py gives its bytes) is refused:
    no HDF5 writer we read makes one, so the file is damaged."""
    try:
        names = list(group.keys())
    except _H5_ERRORS as err:
        raise ReaderError(f"{where}: cannot list its members ({_why(err)}); the file is "
                          f"damaged") from err
    for name in names:
        if not isinstance(name, str):
            raise ReaderError(f"{where}: a member name is not UTF-8 text ({name!r}); the file "
                              f"is damaged")
    return names


def has_member(group: h5py.Group, name: str, where: str) -> bool:
    """Whether ``group`` holds a link called ``name`` (even a dangling one)."""
    try:
        return group.get(name, getlink=True) is not None
    except _H5_ERRORS as err:
        raise ReaderError(f"{where}/{name}: cannot read the link ({_why(err)}); the file is "
                          f"damaged") from err


def _kind(obj: object) -> str:
    if isinstance(obj, h5py.Group):
        return "group"
    if isinstance(obj, h5py.Dataset):
        return "dataset"
    return "named datatype" if isinstance(obj, h5py.Datatype) else type(obj).__name__


def member(group: h5py.Group, name: str, kind: str, where: str) -> Any:
    """``group[name]``, checked to exist and to be a ``kind`` ("group" or "dataset"). External
    links are refused (only the named file is read); a dangling soft link is an error."""
    path = f"{where}/{name}"
    obj = _open(group, name, path, kind)
    want = h5py.Group if kind == "group" else h5py.Dataset
    if not isinstance(obj, want):
        raise ReaderError(f"{path}: is a {_kind(obj)}, expected a {kind}")
    return obj


def _open(group: h5py.Group, name: str, path: str, kind: str = "group or dataset") -> Any:
    """The object a link names, after refusing external and dangling links."""
    try:
        link = group.get(name, getlink=True)
    except _H5_ERRORS as err:
        raise ReaderError(f"{path}: cannot read the link ({_why(err)}); the file is "
                          f"damaged") from err
    if link is None:
        raise ReaderError(f"{path}: missing (expected a {kind})")
    if isinstance(link, h5py.ExternalLink):
        raise ReaderError(f"{path}: is an external link to {link.filename}; only the named "
                          f"file is read (copy the data in, e.g. with h5copy)")
    try:
        obj = group[name]
    except _H5_ERRORS as err:
        if isinstance(link, h5py.SoftLink):
            raise ReaderError(f"{path}: dangling soft link to {link.path}") from err
        raise ReaderError(f"{path}: cannot be opened ({_why(err)}); the file is "
                          f"damaged") from err
    if obj is None:  # h5py's answer for a link it cannot resolve
        raise ReaderError(f"{path}: link cannot be resolved; the file is damaged")
    return obj


def check_tree(f: h5py.File, where: str) -> None:
    """Every link in the file resolves inside it (no external link, no dangling soft link, no
    object that cannot be opened) and no group contains itself through a link. What a writer
    that copies the whole file needs to know before it starts (the audit reads only some
    objects)."""
    open_now: set[int] = set()   # groups on the current path
    done: set[int] = set()       # groups fully checked (a hard link may reach one twice)

    def visit(group: h5py.Group, path: str) -> None:
        key = hash(group.id)
        open_now.add(key)
        _check_attrs(group, f"{where}: {path or '/'}")
        for name in members(group, f"{where}: {path or '/'}"):
            child_path = f"{path}/{name}".lstrip("/")
            obj = _open(group, name, f"{where}: {child_path}")
            if not isinstance(obj, h5py.Group):
                _check_attrs(obj, f"{where}: {child_path}")
                continue
            child = hash(obj.id)
            if child in open_now:
                raise ReaderError(f"{where}: {child_path}: links back to a group that "
                                  f"contains it (a cycle); the file cannot be copied")
            if child not in done:
                if child_path.count("/") > 64:
                    raise ReaderError(f"{where}: {child_path}: groups nested too deeply")
                visit(obj, child_path)
        open_now.discard(key)
        done.add(key)

    visit(f, "")


def _dtype(ds: h5py.Dataset, path: str) -> np.dtype[Any]:
    try:
        dt: np.dtype[Any] = ds.dtype
        return dt
    except _H5_ERRORS as err:
        raise ReaderError(f"{path}: unsupported or damaged datatype ({_why(err)})") from err


def _shape(ds: h5py.Dataset, path: str) -> tuple[int, ...]:
    try:
        shape = ds.shape
    except _H5_ERRORS as err:
        raise ReaderError(f"{path}: damaged dataspace ({_why(err)})") from err
    if shape is None:
        raise ReaderError(f"{path}: has an empty dataspace (no values at all)")
    return tuple(int(n) for n in shape)


def _type_name(dt: np.dtype[Any]) -> str:
    if dt.names is not None:
        return "compound records"
    if h5py.check_string_dtype(dt) is not None:
        info = h5py.check_string_dtype(dt)
        return ("variable-length strings" if info is not None and info.length is None
                else "fixed-length strings")
    if dt.kind == "O":
        return "variable-length or reference values"
    return {"c": "complex numbers", "V": "opaque or array-typed values", "S": "byte strings",
            "U": "strings", "M": "dates", "m": "time deltas"}.get(dt.kind, f"{dt} values")


def _read(ds: h5py.Dataset, path: str, nbytes: int) -> Any:
    limit = _SLACK_BYTES + 1000 * _file_size(ds)
    if nbytes > limit:
        raise ReaderError(f"{path}: claims {nbytes} bytes of values, far more than the file "
                          f"holds; the file is damaged")
    try:
        return ds[()]
    except _H5_ERRORS as err:
        raise ReaderError(f"{path}: cannot read its values ({_why(err)}); the file is "
                          f"damaged") from err


def _file_size(obj: h5py.HLObject) -> int:
    try:
        return int(Path(obj.file.filename).stat().st_size)
    except (OSError, ValueError):
        return 0


def numeric_array(ds: h5py.Dataset, path: str, ndim: tuple[int, ...] = (1, 2, 3, 4)
                  ) -> NDArray[np.float64]:
    """The values of a dataset of numbers (integers, floats, booleans) as float64, with one of
    the allowed numbers of dimensions. Strings, compound, opaque and scalar data are refused."""
    dt = _dtype(ds, path)
    if dt.names is not None or dt.kind not in "biuf":
        raise ReaderError(f"{path}: holds {_type_name(dt)}, expected numbers")
    shape = _shape(ds, path)
    if len(shape) not in ndim:
        what = "a scalar" if not shape else f"{len(shape)}-D, shape {shape}"
        raise ReaderError(f"{path}: is {what}; expected "
                          + " or ".join(f"{n}-D" for n in ndim) + " (one row per step)")
    raw = _read(ds, path, math.prod(shape) * dt.itemsize)
    with np.errstate(over="ignore", invalid="ignore"):  # wider floats: inf, refused later
        return np.asarray(raw, dtype=np.float64)


def read_attr(obj: h5py.HLObject, name: str, where: str) -> Any | None:
    """An attribute's value, or None when it is absent."""
    try:
        if name not in obj.attrs:
            return None
        return obj.attrs[name]
    except _H5_ERRORS as err:
        raise ReaderError(f"{where}: attribute {name!r} cannot be read ({_why(err)})") from err


def attr_text(value: Any, where: str) -> str:
    """An attribute that must be text (str, or UTF-8 bytes)."""
    if isinstance(value, np.ndarray) and value.shape in ((), (1,)):
        value = value.reshape(()).item()
    if isinstance(value, bytes):
        try:
            return value.decode("utf-8")
        except UnicodeDecodeError as err:
            raise ReaderError(f"{where}: is not UTF-8 text") from err
    if isinstance(value, str):
        if not _utf8(value):  # h5py keeps undecodable bytes as lone surrogates
            raise ReaderError(f"{where}: is not UTF-8 text")
        return value
    raise ReaderError(f"{where}: expected text, got {type(value).__name__}")


def _utf8(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _check_attrs(obj: h5py.HLObject, where: str) -> None:
    """Every attribute can be read, and its text is valid UTF-8 (it is copied verbatim)."""
    try:
        names = list(obj.attrs.keys())
    except _H5_ERRORS as err:
        raise ReaderError(f"{where}: attributes cannot be listed ({_why(err)})") from err
    for name in names:
        value = read_attr(obj, name, where)
        texts = (value,) if isinstance(value, str) else (
            value.ravel().tolist() if isinstance(value, np.ndarray) and value.dtype.kind == "O"
            else ())
        if any(isinstance(t, str) and not _utf8(t) for t in texts):
            raise ReaderError(f"{where}: attribute {name!r} is not UTF-8 text")
