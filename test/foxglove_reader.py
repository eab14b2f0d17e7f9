"""A third, independent bag reader: Foxglove's TypeScript libraries (@mcap/core,
@foxglove/rosmsg, @foxglove/rosmsg2-serialization, pinned by test/foxglove/package-lock.json and
installed by scripts/env.sh into ``<venv>/foxglove``), run by Node.js on ``test/foxglove/read_bag.mjs``,
and the comparison of what it decodes with what rosbags decodes."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parent / "foxglove" / "read_bag.mjs"
INSTALL = Path(sys.prefix) / "foxglove"            # scripts/env.sh: npm ci here
STATUS = Path(sys.prefix) / ".ctcr-npm.status"     # why that failed, if it did
UNREACHABLE = "the npm registry is unreachable"    # scripts/env.sh's CTCR_NPM_UNREACHABLE


def foxglove_install() -> Path:
    """The directory holding Foxglove's node_modules. Skips the test only if scripts/env.sh found
    the npm registry unreachable; fails if the install failed otherwise or is missing."""
    status = STATUS.read_text().strip() if STATUS.exists() else ""
    if status == UNREACHABLE:
        pytest.skip(f"Foxglove's readers are not installed: {status} (scripts/env.sh)")
    assert not status, f"Foxglove's readers are not installed: {status}"
    assert (INSTALL / "node_modules" / "@mcap" / "core").is_dir(), \
        f"no {INSTALL}/node_modules: source scripts/env.sh"
    assert shutil.which("node"), "Node.js is not installed"
    return INSTALL


def read_with_foxglove(mcap: Path) -> tuple[dict[str, str], dict[str, list]]:
    """(schema name per topic, [(log_time, message as JSON values)] per topic) as Foxglove's
    libraries read ``mcap`` (the script from stdin: its imports resolve in the install dir)."""
    done = subprocess.run(["node", "--input-type=module", "-", str(mcap)],
                          input=SCRIPT.read_text(), cwd=foxglove_install(), capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    schemas, messages = {}, {}
    for line in done.stdout.splitlines():
        record = json.loads(line)
        if "channel" in record:
            schemas[record["channel"]] = record["schema"]
        else:
            messages.setdefault(record["topic"], []).append((record["log_time"], record["message"]))
    return schemas, messages


def read_with_rosbags(bag_dir: Path) -> tuple[dict[str, str], dict[str, list]]:
    """The same from rosbags' AnyReader, messages as :func:`plain` values."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    schemas, messages = {}, {}
    with AnyReader([bag_dir], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection in reader.connections:
            schemas[connection.topic] = connection.msgtype
        for connection, log_time, raw in reader.messages():
            messages.setdefault(connection.topic, []).append(
                (log_time, plain(reader.deserialize(raw, connection.msgtype))))
    return schemas, messages


def plain(value):
    """A rosbags message as the JSON values read_bag.mjs prints: fields by name, arrays as
    lists, non-finite floats as "NaN", "Infinity", "-Infinity"."""
    if dataclasses.is_dataclass(value):   # the fields; constants and __msgtype__ have defaults
        return {field.name: plain(getattr(value, field.name)) for field in dataclasses.fields(value)
                if field.default is dataclasses.MISSING}
    if isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")
    return value


def in_log_order(messages: list) -> list:
    """(log_time, message) pairs sorted by log time, ties by the message's JSON text."""
    return sorted(messages, key=lambda item: (item[0], json.dumps(item[1], sort_keys=True)))


def assert_foxglove_reads_as_rosbags(bag_dir: Path) -> dict[str, int]:
    """Every channel's schema parses and every message of every topic deserializes with Foxglove's
    libraries, to the values (and log times) rosbags reads; the message count per topic."""
    mcap = next(bag_dir.glob("*.mcap"))
    foxglove_schemas, foxglove = read_with_foxglove(mcap)
    rosbags_schemas, rosbags = read_with_rosbags(bag_dir)
    # A channel registered after the last chunk's messages (a topic discovered at shutdown, no
    # message) is only in the summary section, which Foxglove's stream reader does not yield.
    assert {t: rosbags_schemas[t] for t in rosbags} == {t: foxglove_schemas.get(t) for t in rosbags}
    assert set(foxglove_schemas) <= set(rosbags_schemas)
    assert {t: len(m) for t, m in foxglove.items()} == {t: len(m) for t, m in rosbags.items()}
    for topic, messages in rosbags.items():
        # rosbags yields messages by log time, Foxglove's stream reader in file order (a message
        # may be written after one logged later: several callbacks write), so both are sorted.
        for k, (expected, got) in enumerate(zip(in_log_order(messages), in_log_order(foxglove[topic]))):
            assert got == expected, f"{topic} message {k}: Foxglove {got} != rosbags {expected}"
    return {topic: len(messages) for topic, messages in rosbags.items()}
