"""The installed recorder_node and replay_node launchers as separate processes: SIGTERM finishes
the bag (exit 0); SIGKILL leaves a file whose every completed chunk is still read; bad input to
the launchers and CLI verbs is one error line and exit status 1, never a traceback."""

from __future__ import annotations

import signal
import subprocess
import time

import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from ctcr_planner.__main__ import main as cli
from ctcr_planner.bag.reader import Bag, BagError
from ctcr_planner.ros2_run import PACKAGE, ros2_run_executable

TOPIC = "/bag_process_test"
PAYLOAD = 900            # bytes per message: several messages per 4 KiB chunk
CHUNK_SIZE = 4096


def start_recorder(bag, env, log_path, topics=(TOPIC,), **params):
    """recorder_node (the installed launcher) recording ``topics`` into ``bag``."""
    include = ",".join(f"'^{t}$'" for t in topics)
    args = [str(ros2_run_executable(PACKAGE, "recorder_node")), "--ros-args", "-p", f"bag:={bag}",
            "-p", f"include:=[{include}]", "-p", "discovery_period:=0.1"]
    for name, value in params.items():
        args += ["-p", f"{name}:={value}"]
    return subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL,
                            stderr=open(log_path, "w"))


def publish_into_recorder(ros, process, log_path, count: int) -> None:
    """Publish ``count`` numbered messages once the recorder subscribes, then let them arrive."""
    pub = ros.node("source").create_publisher(String, TOPIC, 1000)
    assert ros.wait_for_subscribers(pub), \
        f"recorder never subscribed: {log_path.read_text()}"
    deadline = time.monotonic() + 10
    while f"recording {TOPIC}" not in log_path.read_text() and time.monotonic() < deadline:
        time.sleep(0.05)
    for i in range(count):
        pub.publish(String(data=f"{i:06d}".ljust(PAYLOAD, "x")))
        ros.executor.spin_once(timeout_sec=0)
    ros.spin_for(1.0)
    assert process.poll() is None, log_path.read_text()


def _numbers(messages) -> list[int]:
    return [int(deserialize_message(m.data, String).data[:6]) for m in messages]


def test_sigkill_loses_at_most_the_open_chunk(ros_localhost, process_env, tmp_path):
    bag, log = tmp_path / "killed", tmp_path / "recorder.log"
    process = start_recorder(bag, process_env, log, chunk_size=CHUNK_SIZE, flush_period=0.0)
    try:
        publish_into_recorder(ros_localhost, process, log, count=200)
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait(10)
    file = bag / "killed_0.mcap"
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(BagError, match="truncated"):
        Bag(bag)
    recovered = Bag(bag, recover=True)
    numbers = _numbers(recovered.messages())
    per_chunk = CHUNK_SIZE // PAYLOAD + 1
    assert recovered.truncated
    missing = sorted(set(range(len(numbers))) - set(numbers))
    assert numbers == list(range(len(numbers))), f"not in order or a gap: missing {missing}"
    assert 200 - per_chunk <= len(numbers) < 200, "only the open chunk is lost"
    # an independent reader and decoder read the same complete chunks
    with open(file, "rb") as stream:
        reader = NonSeekingReader(stream, decoder_factories=[DecoderFactory()])
        decoded = []
        with pytest.raises(EndOfFile):   # no footer: the writer writes whole records
            for _, _, _, msg in reader.iter_decoded_messages(log_time_order=False):
                decoded.append(int(msg.data[:6]))
    assert decoded == numbers


def test_sigterm_finishes_the_bag_and_exits_0(ros_localhost, process_env, tmp_path):
    bag, log = tmp_path / "stopped", tmp_path / "recorder.log"
    process = start_recorder(bag, process_env, log, compression="zstd")
    try:
        publish_into_recorder(ros_localhost, process, log, count=50)
    finally:
        process.send_signal(signal.SIGTERM)
        assert process.wait(20) == 0, log.read_text()
    assert _numbers(Bag(bag).messages()) == list(range(50))
    text = log.read_text()
    assert "stopped recording" in text and f"{TOPIC}: 50" in text, text


def test_launcher_without_ament_prefix_path_records_a_full_session(ros_localhost, process_env,
                                                                   tmp_path):
    """``env -u AMENT_PREFIX_PATH <prefix>/lib/ctcr_planner/recorder_node``: the launcher puts its
    own prefix on the ament path. Its type description service is off, so that prefix's share
    directories are the only source of schemas: without the prefix, /rosout and TOPIC would be
    skipped (before, the first /rosout message killed the recorder)."""
    env = {k: v for k, v in process_env.items() if k != "AMENT_PREFIX_PATH"}
    bag, log = tmp_path / "unsourced", tmp_path / "recorder.log"
    process = start_recorder(bag, env, log, topics=(TOPIC, "/rosout"),
                             start_type_description_service="false")
    try:
        publish_into_recorder(ros_localhost, process, log, count=50)
    finally:
        process.send_signal(signal.SIGTERM)
        assert process.wait(20) == 0, log.read_text()
    recorded = Bag(bag)
    assert _numbers(recorded.messages([TOPIC])) == list(range(50))
    assert recorded.topics["/rosout"].message_count > 0, log.read_text()
    assert "not recording" not in log.read_text()


def _unknown_type_bag(path) -> None:
    """A bag whose only channel has a type that is not installed."""
    path.mkdir()
    with open(path / f"{path.name}_0.mcap", "wb") as stream:
        writer = Writer(stream, compression=CompressionType.NONE)
        writer.start(profile="ros2")
        schema = writer.register_schema("no_such_pkg/msg/Thing", "ros2msg", b"int32 x\n")
        channel = writer.register_channel("/thing", "cdr", schema)
        writer.add_message(channel, log_time=1, publish_time=1, data=b"\x00\x01\x00\x00\x01\x00\x00\x00")
        writer.finish()


def _empty_bag(path) -> None:
    path.mkdir()
    with open(path / f"{path.name}_0.mcap", "wb") as stream:
        writer = Writer(stream, compression=CompressionType.NONE)
        writer.start(profile="ros2")
        writer.finish()


def _truncated_bag(path) -> None:
    _unknown_type_bag(path)
    mcap = path / f"{path.name}_0.mcap"
    mcap.write_bytes(mcap.read_bytes()[:-40])


def _garbage(path) -> None:
    path.write_text("not a bag\n")


BAD_INPUTS = {"missing": (lambda p: None, "no such bag"),
              "garbage": (_garbage, "not an MCAP file"),
              "truncated": (_truncated_bag, "truncated"),
              "empty": (_empty_bag, "no messages"),
              "unknown_type": (_unknown_type_bag, "not installed")}


BAD_CASES = [(kind, verb) for kind in sorted(BAD_INPUTS) for verb in ("plot", "replay", "bag-info")
             if (kind, verb) not in {("unknown_type", "plot"),   # plot decodes only its topics
                                     ("unknown_type", "bag-info"), ("empty", "bag-info")}]


@pytest.mark.parametrize("kind, verb", BAD_CASES)
def test_bad_bags_give_one_error_line_and_status_1(kind, verb, tmp_path, capfd):
    make, words = BAD_INPUTS[kind]
    bag = tmp_path / kind
    make(bag)
    extra = ["-o", str(tmp_path / "plots")] if verb == "plot" else []
    assert cli([verb, str(bag), *extra]) == 1
    lines = capfd.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], lines


@pytest.mark.parametrize("params, words", [([], "parameter 'bag' is required"),
                                           (["-p", "bag:=/no/such/bag"], "no such bag"),
                                           (["-p", "bag:=/tmp", "-p", "rate:=2"], "rate")])
def test_replay_node_launcher_bad_input(params, words, process_env):
    done = subprocess.run([str(ros2_run_executable(PACKAGE, "replay_node")), "--ros-args",
                           *params], env=process_env, capture_output=True, text=True, timeout=60)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    assert len(lines) == 1 and words in lines[0], done.stderr
