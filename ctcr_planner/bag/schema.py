"""Message types by name: classes, and the schema (``ros2msg`` or ``ros2idl``) rosbag2 stores in
an MCAP file.

The schema is what rosbag2_cpp's LocalMessageDefinitionSource produces: the type's ``.msg`` file,
then every dependency (depth-first, each once, sorted per file) after a separator line of 80
``=`` and a ``MSG: pkg/Type`` header; where a ``.msg`` text is missing, the same from the
``.idl`` texts, each (the type's own too) after the separator and an ``IDL: pkg/msg/Type`` header
(MCAP's ros2 profile, rosbag2's docs/message_definition_encoding.md). The texts come from a
:data:`SourceLookup`: the share directories of the ament index (rosbag2's only source) and, for
the recorder, where a file is not there, the sources a node's type description service holds
for the types it uses (REP 2011: rosidl compiles each ``.msg``/``.idl`` text into the type
support), so a type that is installed but not on ``AMENT_PREFIX_PATH``, or whose share directory
lacks its files, still gets its schema.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

PRIMITIVE_TYPES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string wstring"
    .split())
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_IDL_INCLUDE = re.compile(r'^#include\s+"([^"]+)\.idl"', re.MULTILINE)
_SEPARATOR = "=" * 80

# (``pkg/msg/Type``, ``'msg'`` or ``'idl'``) -> the text of that interface file, None if unknown
SourceLookup = Callable[[str, str], "str | None"]


class UnknownTypeError(LookupError):
    """A message type that is not installed (no Python class) or has no definition."""


@dataclass(frozen=True)
class Schema:
    """An MCAP schema of the ros2 profile: ``encoding`` (``ros2msg`` or ``ros2idl``) and text."""

    encoding: str
    text: str


def split_type_name(type_name: str) -> tuple[str, str]:
    """``'pkg/msg/Name'`` or ``'pkg/Name'`` -> ``('pkg', 'Name')``."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise UnknownTypeError(f"not a message type name: {type_name!r}")


def full_type_name(type_name: str) -> str:
    """``'pkg/Name'`` or ``'pkg/msg/Name'`` -> ``'pkg/msg/Name'``."""
    package, name = split_type_name(type_name)
    return f"{package}/msg/{name}"


def message_class(type_name: str):
    """The rosidl Python class of ``type_name`` (``'geometry_msgs/msg/PoseStamped'``)."""
    package, name = split_type_name(type_name)
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        raise UnknownTypeError(f"message type {type_name} is not installed") from None


def share_source(type_name: str, extension: str) -> str | None:
    """``<share>/<pkg>/msg/<Type>.<extension>`` from the ament index, None if there is none."""
    package, name = split_type_name(type_name)
    try:
        path = Path(get_package_share_directory(package)) / "msg" / f"{name}.{extension}"
        return path.read_bytes().decode("utf-8")
    except (PackageNotFoundError, OSError):
        return None


def _msg_dependencies(type_name: str, text: str) -> list[str]:
    """The non-primitive field types of one ``.msg`` text (``pkg/msg/Type``)."""
    package, _ = split_type_name(type_name)
    names = {m for m in _FIELD_TYPE.findall(text) if m not in PRIMITIVE_TYPES}
    return sorted(full_type_name(n if "/" in n else f"{package}/{n}") for n in names)


def _idl_dependencies(type_name: str, text: str) -> list[str]:
    """The ``#include``d types of one ``.idl`` text (``pkg/msg/Type``)."""
    return sorted(set(_IDL_INCLUDE.findall(text)))


@dataclass(frozen=True)
class _Format:
    extension: str
    encoding: str
    dependencies: Callable[[str, str], list[str]]
    header: Callable[[str, bool], str]   # (type, is the schema's own type) -> text before the file


MSG = _Format("msg", "ros2msg", _msg_dependencies, lambda t, own: "" if own else
              "\n{}\nMSG: {}/{}\n".format(_SEPARATOR, *split_type_name(t)))
IDL = _Format("idl", "ros2idl", _idl_dependencies, lambda t, own: f"{_SEPARATOR}\nIDL: {t}\n")


def _definition(type_name: str, fmt: _Format, source: SourceLookup) -> str:
    """The schema text of ``type_name`` in ``fmt``; UnknownTypeError when a file is missing."""
    seen = {type_name}
    parts: list[str] = []

    def append(name: str) -> None:
        text = source(name, fmt.extension)
        if text is None:
            raise UnknownTypeError(f"no .{fmt.extension} file for {name}")
        parts.append(fmt.header(name, name == type_name) + text)
        for dependency in fmt.dependencies(name, text):
            if dependency not in seen:
                seen.add(dependency)
                append(dependency)

    append(type_name)
    return "".join(parts)


def first_source(*sources: SourceLookup) -> SourceLookup:
    """A lookup that asks ``sources`` in turn."""
    def lookup(type_name: str, extension: str) -> str | None:
        return next((text for text in (s(type_name, extension) for s in sources)
                     if text is not None), None)
    return lookup


def message_schema(type_name: str, source: SourceLookup = share_source) -> Schema:
    """The ``ros2msg`` schema of ``type_name`` with all its dependencies, or where a ``.msg`` file
    is missing its ``ros2idl`` schema; UnknownTypeError (naming the missing files) if neither."""
    type_name = full_type_name(type_name)
    missing = []
    for fmt in (MSG, IDL):
        try:
            return Schema(fmt.encoding, _definition(type_name, fmt, source))
        except UnknownTypeError as exc:
            missing.append(str(exc))
    raise UnknownTypeError(f"no definition of {type_name}: {'; '.join(missing)}")


def node_type_sources(node, type_name: str, type_hash: str) -> SourceLookup:
    """The interface files of ``type_name`` and of the types it uses, as ``node``'s type
    description service (``~/get_type_description``) holds them for a type the node uses.

    rclpy (Jazzy) offers a node's type descriptions only as that service; its rcl handler is
    called here directly, which answers at once instead of through a request to the node
    itself. Empty when the node's service is off (``start_type_description_service:=false``)
    or it does not know the type.
    """
    from type_description_interfaces.srv import GetTypeDescription

    service = getattr(getattr(node, "_type_description_service", None),
                      "_type_description_srv", None)
    sources: dict[tuple[str, str], str] = {}
    if service is not None:
        request = GetTypeDescription.Request(type_name=type_name, type_hash=type_hash,
                                             include_type_sources=True)
        response = service.handle_request(request, GetTypeDescription.Response, node.handle)
        if response.successful:
            sources = {(s.type_name, s.encoding): s.raw_file_contents
                       for s in response.type_sources}
    return lambda name, extension: sources.get((name, extension))
