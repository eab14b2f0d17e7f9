"""Message types by name: classes, and the ``ros2msg`` schema text rosbag2 stores in an MCAP file.

The schema text is what rosbag2_cpp's LocalMessageDefinitionSource produces: the type's own
``.msg`` file as on disk, then every dependency (depth-first, each once, sorted per file) after a
separator line of 80 ``=`` and a ``MSG: pkg/Type`` header.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

PRIMITIVE_TYPES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string wstring"
    .split())
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_SEPARATOR = "\n" + "=" * 80 + "\n"


class UnknownTypeError(LookupError):
    """A message type that is not installed (no Python class or no ``.msg`` file)."""


def split_type_name(type_name: str) -> tuple[str, str]:
    """``'pkg/msg/Name'`` or ``'pkg/Name'`` -> ``('pkg', 'Name')``."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise UnknownTypeError(f"not a message type name: {type_name!r}")


def message_class(type_name: str):
    """The rosidl Python class of ``type_name`` (``'geometry_msgs/msg/PoseStamped'``)."""
    package, name = split_type_name(type_name)
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise UnknownTypeError(f"message type {type_name} is not installed") from None


def _msg_file_text(package: str, name: str) -> str:
    try:
        path = Path(get_package_share_directory(package)) / "msg" / f"{name}.msg"
        return path.read_bytes().decode("utf-8")
    except (PackageNotFoundError, OSError):
        raise UnknownTypeError(f"no .msg file for {package}/{name}") from None


def _dependencies(package: str, text: str) -> list[str]:
    """Qualified names (``pkg/Type``) of the non-primitive field types of one ``.msg`` text."""
    names = {m for m in _FIELD_TYPE.findall(text) if m not in PRIMITIVE_TYPES}
    return sorted(n if "/" in n else f"{package}/{n}" for n in names)


def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` schema text of ``type_name``, with all its dependencies."""
    package, name = split_type_name(type_name)
    seen: set[str] = set()
    parts: list[str] = []

    def append_dependencies(pkg: str, text: str) -> None:
        for dep in _dependencies(pkg, text):
            if dep in seen:
                continue
            seen.add(dep)
            dep_pkg, dep_name = split_type_name(dep)
            dep_text = _msg_file_text(dep_pkg, dep_name)
            parts.append(f"{_SEPARATOR}MSG: {dep}\n{dep_text}")
            append_dependencies(dep_pkg, dep_text)

    own = _msg_file_text(package, name)
    parts.append(own)
    append_dependencies(package, own)
    return "".join(parts)
