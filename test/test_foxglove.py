"""The bags as Foxglove reads them: its own TypeScript libraries (test/foxglove_reader.py) parse
every channel's schema and deserialize every message to the values rosbags reads. The demo's bag
is checked in test_demo.py (test_foxglove_reads_the_demo_bag_as_rosbags_does)."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess

import foxglove_reader
import pytest
import yaml
from bag_traffic import make_message, record_traffic
from foxglove_reader import assert_foxglove_reads_as_rosbags
from rclpy.qos import DurabilityPolicy

from ctcr_planner.config import config_dir
from ctcr_planner.nodes.topics import QOS


def with_special_values(topic: str, i: int):
    """The contract traffic, with a NaN, an infinity and a 64-bit count in it."""
    message = make_message(topic, i)
    if topic == "plan_result" and i == 0:
        message.stability_margin = math.nan          # "no converged plan was checked"
        message.final_tip_position.x = -math.inf
    if topic == "plan_result" and i == 1:
        message.header.stamp.sec = -(2 ** 31)        # int32 extremes
        message.iterations = 2 ** 32 - 1              # uint32 maximum
    return message


def test_foxglove_reads_every_topic_of_the_contract_as_rosbags_does(ros, tmp_path):
    bag = tmp_path / "traffic"
    sent = record_traffic(ros, bag, message=with_special_values)
    counts = assert_foxglove_reads_as_rosbags(bag)
    assert counts == {"/" + topic: len(messages) for topic, messages in sent.items()}


# ---- the viewer configurations shipped in config/viewers ------------------------------------------

def field_type(message_type, path: str) -> str:
    """The ROS type string at ``path`` (``points[:].positions[0]``) below ``message_type``; fails
    on a field the type does not have."""
    from ctcr_planner.bag.schema import message_class

    type_name = ""
    for part in path.split("."):
        name, indexed = re.match(r"([a-z_0-9]+)(\[[^]]*\])?$", part).groups()
        fields = message_type.get_fields_and_field_types()
        assert name in fields, (message_type.__name__, name, sorted(fields))
        type_name = fields[name]
        if indexed:   # an element of the sequence or array
            type_name = re.sub(r"^sequence<(.*)>$|\[\d*\]$", r"\1", type_name) or type_name
        if "/" in type_name:
            package, short = type_name.split("/")
            message_type = message_class(f"{package}/msg/{short}")
    return type_name


def topic_types() -> dict:
    """The contract's topics (README table) and their types."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory
    from visualization_msgs.msg import MarkerArray

    from ctcr_planner.msg import ExecutionStatus, PlanProgress, PlanResult

    return {"/planned_backbone": MarkerArray, "/backbone": MarkerArray, "/tip_pose": PoseStamped,
            "/target_pose": PoseStamped, "/joint_states": JointState,
            "/planned_trajectory": JointTrajectory, "/plan_progress": PlanProgress,
            "/execution_status": ExecutionStatus, "/plan_result": PlanResult,
            "/diagnostics": DiagnosticArray}


def layout_panels(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return layout_panels(node["first"]) + layout_panels(node["second"])


def test_the_foxglove_layout_shows_topics_and_fields_of_the_contract():
    layout = json.loads((config_dir() / "viewers" / "foxglove_layout.json").read_text())
    panels = layout["configById"]
    assert sorted(layout_panels(layout["layout"])) == sorted(panels)
    types = topic_types()
    paths = [p["value"] for config in panels.values() for p in config.get("paths", [])]
    paths += [panels["RawMessages!result"]["topicPath"]]
    for message_path in paths:
        topic, _, fields = re.match(r"(/[a-z_]+)(\.?)(.*)", message_path).groups()
        assert topic in types, message_path
        if fields:
            assert field_type(types[topic], fields) in ("double", "uint8", "float"), message_path
    assert set(panels["3D!ctcr"]["topics"]) <= set(types)
    assert panels["DiagnosticSummary!diagnostics"]["topicToRender"] == "/diagnostics"
    assert panels["3D!ctcr"]["followTf"] == panels["3D!ctcr"]["layers"]["grid"]["frameId"] == "ctcr_base"


def test_the_rviz_config_subscribes_the_markers_and_the_tip_with_the_contracts_qos():
    config = yaml.safe_load((config_dir() / "viewers" / "ctcr_planner.rviz").read_text())
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "ctcr_base"
    types = topic_types()
    shown = {}
    for display in manager["Displays"]:
        if "Topic" in display:
            topic = display["Topic"]
            qos = QOS[topic["Value"].lstrip("/")]
            latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
            assert topic["Durability Policy"] == ("Transient Local" if latched else "Volatile")
            assert topic["Reliability Policy"] == "Reliable" and topic["Depth"] == qos.depth
            shown[topic["Value"]] = display["Class"].split("/")[-1]
    assert shown == {"/planned_backbone": "MarkerArray", "/backbone": "MarkerArray", "/tip_pose": "Pose"}
    assert all(types[t].__name__ in ("MarkerArray", "PoseStamped") for t in shown)


# ---- the set-up step: npm ci, or why not ---------------------------------------------------------

def test_the_set_up_tells_an_unreachable_registry_apart_and_the_tests_then_skip(tmp_path,
                                                                               monkeypatch):
    """scripts/env.sh's ctcr_npm_install against a registry that does not answer (a closed port on
    this machine): status 'unreachable', which makes the Foxglove tests skip; any other status
    fails them."""
    repo = foxglove_reader.SCRIPT.parents[2]
    venv = tmp_path / "venv"
    probe = ('source <(sed -n "/^ctcr_npm_install()/,/^}/p;/^CTCR_NPM_UNREACHABLE=/p" '
             'scripts/env.sh) && CTCR_ROOT="$PWD" && ctcr_npm_install')
    env = {**os.environ, "CTCR_VENV": str(venv), "npm_config_registry": "http://127.0.0.1:9/",
           "npm_config_fetch_retries": "0", "npm_config_cache": str(tmp_path / "cache")}
    done = subprocess.run(["bash", "-c", probe], cwd=repo, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 1, done.stderr
    assert (venv / ".ctcr-npm.status").read_text().strip() == foxglove_reader.UNREACHABLE
    assert "the npm registry is unreachable" in done.stderr
    monkeypatch.setattr(foxglove_reader, "STATUS", venv / ".ctcr-npm.status")
    with pytest.raises(pytest.skip.Exception, match="unreachable"):
        foxglove_reader.foxglove_install()
    (venv / ".ctcr-npm.status").write_text("npm ci failed (log: x)\n")
    with pytest.raises(AssertionError, match="npm ci failed"):
        foxglove_reader.foxglove_install()
