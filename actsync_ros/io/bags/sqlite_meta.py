"""A ROS 2 bag directory with sqlite3 storage, as rosbags' reader sees it once open: its
connections (topic, type, message count, type hash), start time and type store, taken from
``metadata.yaml`` and the databases' message definitions, as rosbags takes them.

rosbags' reader also opens each database's storage, which counts every topic's rows with a
join over the whole messages table (once per topic: a full read of the file each time) and
then uses the counts of ``metadata.yaml`` instead. The batch reader reads every row once
anyway, so it opens the bag this way and leaves rosbags' reader to the paths that need it
(the generic reader, messages decoded one by one). Anything this module does not read the
way rosbags does (a newer metadata version, compression, a definition it cannot parse, a
type hash that does not match) returns None: rosbags' reader opens the bag and says what is
wrong.
"""
from __future__ import annotations

from pathlib import Path, PurePath
from typing import Any, NamedTuple

__all__ = ["BagConnection", "SqliteBagMeta", "sqlite_bag_meta"]

#: the highest ``metadata.yaml`` version rosbags reads
_MAX_VERSION = 9


class BagConnection(NamedTuple):
    topic: str
    msgtype: str
    msgcount: int
    digest: str     # the type's hash as ``metadata.yaml`` gives it ("" when none)


class SqliteBagMeta(NamedTuple):
    files: tuple[Path, ...]
    connections: tuple[BagConnection, ...]
    start_ns: int
    typestore: Any


def sqlite_bag_meta(path: Path, info: dict[str, Any], default_typestore: Any,
                    errors: tuple[type[BaseException], ...]) -> SqliteBagMeta | None:
    """The bag directory ``path`` whose ``metadata.yaml`` holds ``info``
    (``rosbag2_bagfile_information``), or None where rosbags' reader must open it.
    ``errors``: what a damaged database or definition raises (then None too)."""
    try:
        if int(info["version"]) > _MAX_VERSION or info["storage_identifier"] != "sqlite3" \
                or info.get("compression_mode") or info.get("compression_format"):
            return None
        files = tuple(path / PurePath(str(x)).name for x in info["relative_file_paths"])
        conns = []
        for x in info["topics_with_message_count"]:
            tm = x["topic_metadata"]
            if tm["serialization_format"] != "cdr":
                return None
            conns.append(BagConnection(str(tm["name"]), str(tm["type"]), int(x["message_count"]),
                                       str(tm.get("type_description_hash", "") or "")))
        count = int(info["message_count"])
        start = int(info["starting_time"]["nanoseconds_since_epoch"])
        int(info["duration"]["nanoseconds"])
    except (KeyError, TypeError, ValueError, AttributeError):
        return None
    if not files or not all(f.is_file() for f in files):
        return None
    try:
        defs = _definitions(files, {c.msgtype for c in conns})
        if defs is None:
            return None
        store = _typestore(conns, defs, default_typestore)
    except errors:
        return None
    if store is None:
        return None
    return SqliteBagMeta(files, tuple(conns), start if count else 2 ** 63 - 1, store)


def _definitions(files: tuple[Path, ...], types: set[str]
                 ) -> dict[str, tuple[str, str]] | None:
    """Type -> (encoding, definition): for each type, the first database (in file order)
    whose topics table names it and whose message_definitions table defines it (its first
    row), as rosbags' directory reader picks them. None when a database is not a bag."""
    import apsw

    out: dict[str, tuple[str, str]] = {}
    for f in files:
        con = apsw.Connection(f"file:{f}?immutable=1",
                              flags=apsw.SQLITE_OPEN_READONLY | apsw.SQLITE_OPEN_URI)
        try:
            tables = con.execute("SELECT count(*) FROM sqlite_master WHERE type='table' AND "
                                 "name IN ('messages', 'topics')").fetchall()
            if tables != [(2,)]:
                return None
            schema = -1
            if con.execute("PRAGMA table_info(schema)").fetchall():
                row = con.execute("SELECT schema_version FROM schema").fetchone()
                schema = int(row[0]) if row else -1
            if schema < 4:   # no definitions stored (rosbags: none for this file)
                continue
            named = {str(t) for (t,) in con.execute("SELECT type FROM topics")} & types
            for typ, enc, text in con.execute("SELECT topic_type, encoding, "
                                              "encoded_message_definition FROM "
                                              "message_definitions ORDER BY id"):
                if typ in named and typ not in out:
                    if enc not in ("ros2msg", "ros2idl"):
                        return None
                    out[typ] = (enc, text)
                named.discard(typ)
        finally:
            con.close()
    return out


def _typestore(conns: list[BagConnection], defs: dict[str, tuple[str, str]],
               default_typestore: Any) -> Any:
    """The type store rosbags' any-reader builds: the bag's own definitions where it has
    any (each type's digest checked), else the default store's types; None on a mismatch."""
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    typs: dict[str, Any] = {}
    digests: dict[str, str] = {}
    defined = [c for c in conns if c.msgtype in defs]
    for c in defined:
        enc, text = defs[c.msgtype]
        if enc == "ros2msg":
            typs.update(get_types_from_msg(text, c.msgtype))
        else:
            sep = "=" * 80 + "\n"
            if text.startswith(f"{sep}IDL: "):
                for part in text.split(sep)[1:]:
                    hdr, idl = part.split("\n", 1)
                    if not hdr.startswith("IDL: "):
                        return None
                    typs.update(get_types_from_idl(idl))
            else:
                typs.update(get_types_from_idl(text))
        if c.digest:
            digests[c.msgtype] = c.digest
    if not defined and conns:
        typs.update(default_typestore.fielddefs)
    store = get_typestore(Stores.EMPTY)
    store.register(typs)
    if any(store.hash_rihs01(t) != d for t, d in digests.items()):
        return None
    return store
