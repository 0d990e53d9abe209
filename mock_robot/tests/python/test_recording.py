"""A reach recording read back with the independent `mcap` package.

The recording is conftest.py's `recording`: one reach on an isolated mock cell, recorded.
"""

import json
from collections import defaultdict

from mcap.reader import make_reader

# Topic -> (schema name, message encoding).
CHANNELS = {
    "/joint_states": ("hpreach.JointState", "json"),
    "/commanded": ("hpreach.CommandedMove", "json"),
    "/measurement": ("hpreach.Measurement", "json"),
    "/learner/request": ("hpreach.StepRequest", "json"),
    "/learner/answer": ("hpreach.StepAnswer", "json"),
    "/tf": ("foxglove.FrameTransforms", "protobuf"),
    "/scene": ("foxglove.SceneUpdate", "protobuf"),
    "/camera/left/image": ("foxglove.RawImage", "protobuf"),
    "/camera/right/image": ("foxglove.RawImage", "protobuf"),
    "/camera/left/annotations": ("foxglove.ImageAnnotations", "protobuf"),
    "/camera/right/annotations": ("foxglove.ImageAnnotations", "protobuf"),
    "/log": ("foxglove.Log", "protobuf"),
    "/truth/tip": ("foxglove.Point3InFrame", "protobuf"),
    "/truth/target": ("foxglove.Point3InFrame", "protobuf"),
}


def _read(path):
    """Per topic: the schema, the channel and its messages' (log time, data)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        by_topic = defaultdict(list)
        meta = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            meta[channel.topic] = (schema.name if schema else None, channel.message_encoding)
            by_topic[channel.topic].append((message.log_time, message.data))
    return summary, meta, by_topic


def _metadata(path):
    """The file's metadata records: {name: {key: value}}."""
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def test_the_recording_has_every_channel_with_its_schema(recording):
    path, _ = recording
    summary, meta, by_topic = _read(path)
    assert summary is not None, "no summary: the file was not finished"
    topics = {c.topic for c in summary.channels.values()}
    assert set(CHANNELS) <= topics, sorted(topics)
    for topic, (schema, encoding) in CHANNELS.items():
        assert by_topic[topic], f"no message on {topic}"
        assert meta[topic] == (schema, encoding), (topic, meta[topic])
    # The statistics agree with what is in the file.
    counts = {summary.channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items()}
    for topic, messages in by_topic.items():
        assert counts[topic] == len(messages), topic


def test_timestamps_are_monotonic_per_channel(recording):
    path, _ = recording
    _, _, by_topic = _read(path)
    for topic, messages in by_topic.items():
        times = [t for t, _ in messages]
        assert times == sorted(times), f"{topic}: log times go back"


def test_joint_states_come_at_the_rtde_rate_over_the_reach(recording):
    path, _ = recording
    _, _, by_topic = _read(path)
    states = [json.loads(d) for _, d in by_topic["/joint_states"]]
    assert len(states) > 50, len(states)
    # The controller's clock gives the rate and the duration.
    clock = [s["controller_time_s"] for s in states]
    steps = sorted(b - a for a, b in zip(clock, clock[1:]))
    period_s = steps[len(steps) // 2]
    assert 1 / 600 < period_s < 1 / 100, period_s  # 125 Hz (CB3) .. 500 Hz (e-Series)
    expected = round((clock[-1] - clock[0]) / period_s) + 1
    # hpd's RTDE client got every sample of the span (its counter has one per package) ...
    seqs = [s["seq"] for s in states]
    assert seqs == sorted(set(seqs)), "samples repeated or out of order"
    assert seqs[-1] - seqs[0] + 1 == expected, (seqs[0], seqs[-1], expected)
    # ... and the recording holds every one of them (the recorder taps the RTDE client, not
    # the newest-wins state), less only what its queues dropped and counted, which the
    # file's metadata says.
    counters = _metadata(path)["hpreach.recording"]
    missing = expected - len(states)
    assert missing == int(counters["missed"]), (missing, counters)
    assert missing <= int(counters["dropped"]) + int(counters["rtde_dropped"]), counters
    assert int(counters["joint_states"]) == len(states), counters
    for s in states:
        assert len(s["q_rad"]) == 6 and len(s["qd_rad_s"]) == 6


def test_each_measurement_has_one_image_pair_with_its_detections(recording):
    path, _ = recording
    _, _, by_topic = _read(path)
    measurements = [json.loads(d) for _, d in by_topic["/measurement"]]
    assert measurements, "no measurement"
    n = len(measurements)
    for topic in ("/camera/left/image", "/camera/right/image",
                  "/camera/left/annotations", "/camera/right/annotations"):
        assert len(by_topic[topic]) == n, (topic, len(by_topic[topic]), n)
    # Each measurement's frames are logged with it.
    left = [t for t, _ in by_topic["/camera/left/image"]]
    right = [t for t, _ in by_topic["/camera/right/image"]]
    assert left == right
    # Each measurement with a residual has its Δp; one without says why.
    for m in measurements:
        assert (m["residual_m"] is not None) == (m["error"] is None), m


def test_the_log_holds_the_journal_lines_and_the_learner_its_steps(recording):
    path, _ = recording
    _, _, by_topic = _read(path)
    assert len(by_topic["/learner/request"]) == len(by_topic["/learner/answer"]) >= 1
    requests = [json.loads(d) for _, d in by_topic["/learner/request"]]
    iterations = [r["iteration"] for r in requests]
    assert iterations == sorted(set(iterations)) and iterations[0] >= 1, iterations
    logs = by_topic["/log"]
    # foxglove.Log carries the journal line as its message: the first starts the reach,
    # the last ends it (protobuf: the JSON text is in the bytes as it is).
    assert b'"type":"reach"' in logs[0][1]
    assert b'"type":"reach_end"' in logs[-1][1]
