"""`pushbench export rosbag2`, read by the pure-Python `rosbags` (no ROS install): the bag
opens, lists its topics and types, every message deserializes through the bag's own message
definitions, and poses, actions, values and rewards are the audit log's records, one message
per logged step. Bad input: a log cut short, an existing --out, an unknown episode."""

import json
import os
import pathlib
import subprocess

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

PERIOD_NS = 40_000_000  # 20 physics steps of 2 ms: push-v1's control period

POSE_TOPICS = ["/pushbench/gripper/pose", "/pushbench/object/pose", "/pushbench/object/pose_seen", "/pushbench/goal/pose"]
TYPES = {
    **{t: "geometry_msgs/msg/PoseStamped" for t in POSE_TOPICS},
    "/pushbench/values": "std_msgs/msg/Float32MultiArray",
    "/pushbench/action": "std_msgs/msg/Float32MultiArray",
    "/pushbench/reward": "std_msgs/msg/Float32MultiArray",
    "/pushbench/events": "std_msgs/msg/String",
    "/pushbench/condition": "std_msgs/msg/String",
}


@pytest.fixture(scope="module")
def evaluation(repo, pushbench_bin, tmp_path_factory):
    """A tiny DQN run evaluated on the smoke panel (3 conditions × 3 seeds): its audit log."""
    tmp = tmp_path_factory.mktemp("rosbag2")
    run = tmp / "run"
    pb = lambda *a: subprocess.run([pushbench_bin, *a], cwd=repo, check=True, capture_output=True)  # noqa: E731
    pb("train", "--config", "tests/fixtures/tiny-dqn.toml", "--seed", "2", "--total-timesteps", "400",
       "--eval-every", "0", "--checkpoint-every", "400", "--no-tensorboard", "--out", run)
    pb("eval", "--checkpoint", run, "--panel", "panels/smoke.toml", "--out", run / "eval")
    return run / "eval" / "audit.mcap"


def export(repo, pushbench_bin, *args):
    return subprocess.run([pushbench_bin, "export", "rosbag2", *map(str, args)], cwd=repo, capture_output=True, text=True)


def audit_records(path):
    """(transitions, scenes) of an audit log, through the official MCAP reader."""
    transitions, scenes = {}, {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            rec = json.loads(message.data)
            if channel.topic == "/transitions":
                transitions[(rec["episode"], rec["step"])] = rec
            elif channel.topic == "/scene":
                scenes[(rec["episode"], rec["step"])] = {t["child_frame_id"]: t for t in rec["transforms"]}
    return transitions, scenes


def read_bag(path):
    """{topic: [(bag time, message)]} and the connections' (topic, type), every message
    deserialized with the types the bag itself defines (AnyReader parses its ros2msg schemas)."""
    out = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        conns = sorted((c.topic, c.msgtype) for c in reader.connections)
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return conns, out


def test_the_bag_holds_the_logged_episodes(repo, pushbench_bin, evaluation, tmp_path):
    bag = tmp_path / "bag"
    r = export(repo, pushbench_bin, evaluation, "--out", bag)
    assert r.returncode == 0, r.stderr
    meta = YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    assert [t["topic_metadata"]["serialization_format"] for t in meta["topics_with_message_count"]] == ["cdr"] * len(TYPES)

    conns, msgs = read_bag(bag)
    assert conns == sorted(TYPES.items())
    transitions, scenes = audit_records(evaluation)
    episodes = json.loads(meta["custom_data"]["pushbench.episodes"])
    assert sum(e["steps"] for e in episodes) == len(transitions)
    assert len(msgs["/pushbench/condition"]) == len(episodes) == 9
    for topic in TYPES:
        if topic != "/pushbench/condition":
            assert len(msgs[topic]) == len(transitions), topic
    assert meta["message_count"] == sum(len(v) for v in msgs.values())

    # Episodes in their own bag-time spans, in order, and each message in its episode's span.
    spans = [(e["start_ns"], e["end_ns"]) for e in episodes]
    assert all(a[1] < b[0] for a, b in zip(spans, spans[1:]))
    index = [(e["episode"], s) for e in episodes for s in range(e["steps"])]
    length = {e["episode"]: e["steps"] for e in episodes}
    for k, (episode, step) in enumerate(index):
        rec = transitions[(episode, step)]
        start = spans[[e["episode"] for e in episodes].index(episode)][0]
        for topic in ["/pushbench/action", "/pushbench/reward", "/pushbench/values", *POSE_TOPICS]:
            assert msgs[topic][k][0] == start + step * PERIOD_NS, (topic, episode, step)
        for topic in POSE_TOPICS:
            stamp = msgs[topic][k][1].header.stamp
            assert stamp.sec * 10**9 + stamp.nanosec == step * PERIOD_NS
            assert msgs[topic][k][1].header.frame_id == "world"
        action = msgs["/pushbench/action"][k][1]
        assert action.layout.dim[0].label == "action_id" and action.data.tolist() == [rec["action_id"]]
        terms = rec["terms"]
        want = [rec["reward"], terms["progress"], terms["reach"], terms["success"], terms["collision"], terms["force_spike"]]
        assert np.array_equal(msgs["/pushbench/reward"][k][1].data, np.float32(want))
        assert np.array_equal(msgs["/pushbench/values"][k][1].data, np.float32(rec["q_all"]))
        # The true poses are the log's scene frame of the state the action was chosen in.
        frames = scenes[(episode, step)]
        for topic, frame in [("/pushbench/gripper/pose", "gripper"), ("/pushbench/object/pose", "object"),
                             ("/pushbench/goal/pose", "goal")]:
            p, q = msgs[topic][k][1].pose.position, msgs[topic][k][1].pose.orientation
            t, r = frames[frame]["translation"], frames[frame]["rotation"]
            assert (p.x, p.y, p.z) == (t["x"], t["y"], t["z"]), (topic, episode, step)
            assert (q.x, q.y, q.z, q.w) == (r["x"], r["y"], r["z"], r["w"]), (topic, episode, step)
        events = json.loads(msgs["/pushbench/events"][k][1].data)
        assert (events["episode"], events["step"]) == (episode, step)
        # Only an episode's last step ends it, as its record says.
        assert (events["end"] is not None) == (step + 1 == length[episode]) == (rec["terminated"] or rec["truncated"])
    # The camera shift moves only what the robot sees: its perceived pose differs from the
    # true one there, and equals it (to float32) under the nominal condition.
    by_condition = {}
    for k, (episode, step) in enumerate(index):
        seen, true = msgs["/pushbench/object/pose_seen"][k][1].pose.position, msgs["/pushbench/object/pose"][k][1].pose.position
        by_condition.setdefault(transitions[(episode, step)]["condition"], []).append(abs(seen.x - true.x))
    assert max(by_condition["nominal"]) < 1e-6
    assert min(by_condition["camera-shift-2cm"]) > 0.01


def test_images_are_the_episode_through_its_camera(repo, pushbench_bin, evaluation, tmp_path):
    bag = tmp_path / "bag"
    r = export(repo, pushbench_bin, evaluation, "--out", bag, "--episodes", "0-0,0", "--images")
    if r.returncode != 0 and "GL" in r.stderr and os.environ.get("PUSHBENCH_ALLOW_NO_EGL") == "1":
        pytest.skip(f"no EGL (PUSHBENCH_ALLOW_NO_EGL=1): {r.stderr}")
    assert r.returncode == 0, r.stderr
    _, msgs = read_bag(bag)
    assert len(msgs["/pushbench/condition"]) == 1  # "0-0,0" names episode 0 once
    images = [m for _, m in msgs["/pushbench/camera/image"]]
    assert len(images) == len(msgs["/pushbench/action"]) > 1
    first = images[0]
    assert (first.encoding, first.width, first.height, first.step) == ("rgb8", 320, 240, 960)
    assert len(first.data) == 320 * 240 * 3 and first.data.std() > 5  # a picture, not a blank frame
    assert not np.array_equal(images[0].data, images[-1].data)  # the scene moved


def test_bad_input_is_refused(repo, pushbench_bin, evaluation, tmp_path):
    # An existing --out.
    (tmp_path / "exists").mkdir()
    r = export(repo, pushbench_bin, evaluation, "--out", tmp_path / "exists")
    assert r.returncode != 0 and f"{tmp_path / 'exists'} exists" in r.stderr, r.stderr
    # An unknown episode, naming the ids the log holds.
    r = export(repo, pushbench_bin, evaluation, "--out", tmp_path / "unknown", "--episodes", "3,42")
    assert r.returncode != 0 and "no episode 42" in r.stderr and "ids 0-8" in r.stderr, r.stderr
    assert not (tmp_path / "unknown").exists()
    # A log cut short: the complete episodes are exported, the cut one named, exit 1 unless
    # --allow-incomplete.
    cut = tmp_path / "cut.mcap"
    data = evaluation.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    r = export(repo, pushbench_bin, cut, "--out", tmp_path / "cut-bag")
    assert r.returncode != 0 and "only in part" in r.stderr, r.stderr
    named = int(r.stderr.split("episode ")[1].split(" ")[0])
    _, msgs = read_bag(tmp_path / "cut-bag")
    exported = {json.loads(m.data)["episode"] for _, m in msgs["/pushbench/condition"]}
    assert exported and named not in exported
    transitions, _ = audit_records(evaluation)
    assert len(msgs["/pushbench/action"]) == sum(1 for (e, _) in transitions if e in exported)
    r = export(repo, pushbench_bin, cut, "--out", tmp_path / "cut-bag-2", "--allow-incomplete")
    assert r.returncode == 0 and f"episode {named} only in part" in r.stderr, r.stderr
