"""The ``replay`` verb (ctcr_planner.nodes.cli): its options become the replay_node's parameters."""

from __future__ import annotations

import argparse
import subprocess
import sys

from ctcr_planner.nodes.cli import add_replay_parser, replay_ros_args


def parse(*argv):
    parser = argparse.ArgumentParser()
    add_replay_parser(parser.add_subparsers(dest="verb", required=True))
    return parser.parse_args(["replay", *argv])


def test_the_options_are_the_node_parameters():
    assert replay_ros_args(parse("b")) == [
        "--ros-args", "-p", "bag:=b", "-p", "rate:=1.0", "-p", "start_offset:=0.0",
        "-p", "loop:=false", "-p", "wait_for_subscribers:=5.0"]
    args = replay_ros_args(parse("b", "--rate", "2", "--loop", "--topics", "/a", "b",
                                 "--start-offset", "1.5", "--wait-for-subscribers", "0"))
    assert args[1:] == ["-p", "bag:=b", "-p", "rate:=2.0", "-p", "start_offset:=1.5",
                        "-p", "loop:=true", "-p", "wait_for_subscribers:=0.0",
                        "-p", "topics:=[/a,b]"]


def test_a_missing_bag_fails_before_the_node_module_is_imported(tmp_path):
    probe = ("import sys; from ctcr_planner.__main__ import main; status = main(['replay', "
             f"{str(tmp_path / 'none')!r}]); "
             "print('ctcr_planner.nodes.replay_node' in sys.modules); "
             "sys.exit(status)")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    assert done.stderr.strip() == f"ctcr_planner replay: error: no such bag: {tmp_path / 'none'}"
    assert done.stdout.split() == ["False"]
