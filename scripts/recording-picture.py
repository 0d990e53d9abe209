#!/usr/bin/env python3
"""One picture of a reach recording (MCAP), for a README that cannot assume Foxglove.

Left: the needle tip's path in 3-D (base frame, mm), from `/tf` (base -> flange, composed
with the static flange -> tip), the target and the measured marks (`/scene`), the planned
coarse path, and the mock's true tip and target (`/truth/*`) when the recording has them.
Right: one camera frame (`/camera/left/image`, default the first measurement's: the tip still
apart from the mark) with its annotations (`/camera/left/annotations`) and the measurement
(`/measurement`) in words.

    scripts/recording-picture.py REACH.mcap --out docs/reach-recording.png

Needs mcap, mcap-protobuf-support and matplotlib (scripts/python-venv.sh makes a venv
with them). Exit 2 on a file it cannot read, with the reason.
"""

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mcap.decoder import DecoderFactory  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory  # noqa: E402


class JsonDecoderFactory(DecoderFactory):
    """hpd's own channels (`hpreach.*`) are JSON."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding == "json":
            return lambda data: json.loads(data)
        return None


def read(path):
    """Per topic, the decoded messages in log-time order as (log time ns, message)."""
    by_topic = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[JsonDecoderFactory(), ProtobufDecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            by_topic[channel.topic].append((message.log_time, decoded))
    return by_topic


def quat_matrix(q):
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def tip_path(by_topic):
    """The tip (m, base frame) at each base -> flange pose of /tf."""
    flange_to_tip = None
    flange_poses = []
    for _, msg in by_topic["/tf"]:
        for t in msg.transforms:
            v = np.array([t.translation.x, t.translation.y, t.translation.z])
            if (t.parent_frame_id, t.child_frame_id) == ("flange", "tip"):
                flange_to_tip = v
            elif (t.parent_frame_id, t.child_frame_id) == ("base", "flange"):
                flange_poses.append((quat_matrix(t.rotation), v))
    if flange_to_tip is None or not flange_poses:
        raise ValueError("/tf has no flange -> tip or no base -> flange transform")
    return np.array([r @ flange_to_tip + p for r, p in flange_poses])


def scene_points(by_topic):
    """The spheres of /scene by entity id (m, base frame), and the coarse path's points."""
    spheres = defaultdict(list)
    path = None
    for _, msg in by_topic["/scene"]:
        for e in msg.entities:
            for s in e.spheres:
                p = s.pose.position
                spheres[e.id].append(np.array([p.x, p.y, p.z]))
            for line in e.lines:
                path = np.array([[p.x, p.y, p.z] for p in line.points])
    return spheres, path


def last_point(by_topic, topic):
    if not by_topic.get(topic):
        return None
    p = by_topic[topic][-1][1].point
    return np.array([p.x, p.y, p.z])


def draw_path(ax, by_topic):
    path = tip_path(by_topic) * 1e3
    spheres, coarse = scene_points(by_topic)
    if coarse is not None and len(coarse):
        c = coarse * 1e3
        ax.plot(c[:, 0], c[:, 1], c[:, 2], "--", color="#3399ff", lw=1, label="planned coarse path")
    ax.plot(path[:, 0], path[:, 1], path[:, 2], color="#222222", lw=1.6, label="needle tip (/tf)")
    ax.scatter(*path[0], color="#222222", marker="o", s=25, label="start")
    for name, colour, marker, label in (("target", "#19b319", "o", "target asked"), ("measured mark", "#ff8000", "x", "measured mark")):
        pts = spheres.get(name)
        if pts:
            p = np.array(pts) * 1e3
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], color=colour, marker=marker, s=40,
                       label=f"{label} (/scene)" + (f", {len(p)}" if len(p) > 1 else ""))
    for topic, colour, marker, label in (
        ("/truth/target", "#8b00ff", "*", "true target (mock)"),
        ("/truth/tip", "#d62728", "^", "true tip at the end (mock)"),
    ):
        p = last_point(by_topic, topic)
        if p is not None:
            ax.scatter(*(p * 1e3), color=colour, marker=marker, s=70, label=label)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    # Equal scale on the three axes: a path's shape is its shape.
    lo = path.min(axis=0)
    hi = path.max(axis=0)
    mid = (lo + hi) / 2
    half = max((hi - lo).max() / 2, 5.0)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.legend(loc="upper left", fontsize=8)
    return path


def draw_frame(ax, by_topic, index):
    images = by_topic.get("/camera/left/image", [])
    if not images:
        ax.text(0.5, 0.5, "no camera frame in the recording", ha="center", va="center")
        ax.axis("off")
        return None
    index = index if index is not None else 0
    if not -len(images) <= index < len(images):
        raise ValueError(f"--frame {index}: the recording has {len(images)} camera frames")
    t_ns, img = images[index]
    data = np.frombuffer(img.data, dtype=np.uint8)
    if img.encoding != "mono8" or len(data) < img.step * img.height:
        raise ValueError(f"/camera/left/image: {img.encoding} {img.width}x{img.height} is not mono8")
    pixels = data[: img.step * img.height].reshape(img.height, img.step)[:, : img.width]
    ax.imshow(pixels, cmap="gray", vmin=0, vmax=255)
    # The annotations logged with this frame.
    for at, ann in by_topic.get("/camera/left/annotations", []):
        if at != t_ns:
            continue
        for p in ann.points:
            c = p.outline_color
            xy = np.array([[q.x, q.y] for q in p.points])
            ax.scatter(xy[:, 0], xy[:, 1], s=60, facecolors="none", edgecolors=[(c.r, c.g, c.b)],
                       linewidths=1.8)
        for t in ann.texts:
            c = t.text_color
            ax.text(t.position.x, t.position.y, t.text, color=(c.r, c.g, c.b), fontsize=9)
    measurements = [m for at, m in by_topic.get("/measurement", []) if at == t_ns]
    caption = f"left eye, camera frame {index % len(images) + 1} of {len(images)}"
    if measurements:
        m = measurements[0]
        if m.get("dp_m") is not None:
            dp = np.array(m["dp_m"]) * 1e3
            caption += (f"\ntarget - tip [{dp[0]:.2f}, {dp[1]:.2f}, {dp[2]:.2f}] mm, "
                        f"|d| {np.linalg.norm(dp):.3f} mm")
            if m.get("sigma_m") is not None:
                caption += f", 1-sigma {m['sigma_m'] * 1e3:.3f} mm"
        elif m.get("error"):
            caption += f"\n{m['error']}"
    ax.set_title(caption, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    return index


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("recording", type=Path, help="a reach recording (.mcap)")
    ap.add_argument("--out", type=Path, required=True, help="the PNG to write")
    ap.add_argument("--width", type=int, default=1600, help="picture width (px)")
    ap.add_argument("--height", type=int, default=700, help="picture height (px)")
    ap.add_argument("--frame", type=int, default=None,
                    help="which camera frame to show (0, the default, is the first; -1 the last)")
    a = ap.parse_args(argv)
    if not (200 <= a.width <= 8000 and 200 <= a.height <= 8000):
        ap.error(f"--width {a.width} and --height {a.height} must each be 200 to 8000 px")
    try:
        by_topic = read(a.recording)
    except (OSError, Exception) as e:  # the mcap reader raises its own exceptions
        print(f"recording-picture: {a.recording}: {e} (is it a finished reach recording?)",
              file=sys.stderr)
        return 2
    dpi = 100
    fig = plt.figure(figsize=(a.width / dpi, a.height / dpi), dpi=dpi)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    try:
        path = draw_path(ax3, by_topic)
        draw_frame(ax2, by_topic, a.frame)
    except ValueError as e:
        print(f"recording-picture: {a.recording}: {e}", file=sys.stderr)
        return 2
    ends = [m for _, m in by_topic.get("/log", []) if '"type":"reach_end"' in m.message]
    title = f"{a.recording.name}: {len(path)} tip poses"
    if ends:
        end = json.loads(ends[-1].message)
        residual = end.get("residual_mm", end.get("measured_residual_mm"))
        if residual is not None:
            title += f", last residual {residual:.3f} mm"
        title += f", {'ok' if end.get('ok') else 'not ok'}"
    fig.suptitle(title, fontsize=11)
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.04, top=0.88, wspace=0.08)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    # Written beside the target, then renamed: a reader never sees half a picture.
    tmp = a.out.with_name(f".{a.out.name}.tmp")
    fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    tmp.replace(a.out)
    print(f"wrote {a.out} ({a.width}x{a.height})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
