"""Draws a flight log's 3D scene at three instants into one PNG, from the scene messages only.

Reads `/tf` (foxglove.FrameTransforms), `/scene` and `/scene/static` (foxglove.SceneUpdate)
with mcap-protobuf-support, replays them up to each instant as a Foxglove 3D panel would
(entities replaced by id, deletions applied, frame-locked entities placed with the latest
transform of their frame), and draws every cube, sphere, line and text primitive with
matplotlib in ENU (x east, y north, z up). Only the instants are chosen from another
channel: seconds after the first FOLLOW_TRAJ transition (`/mission/transition`).

    .venv/bin/python scripts/scene_png.py LOG.mcap OUT.png [--at -1 5.2 10.5]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from groundstation.flightlog import scene as sc
from groundstation.flightlog.scene import rotate


@dataclass(frozen=True)
class Frame:
    """A frame's pose in NED: translation (m) and rotation quaternion (x, y, z, w)."""

    t: np.ndarray
    q: tuple[float, float, float, float]

    def apply(self, p) -> np.ndarray:
        return self.t + np.array(rotate(self.q, p))


def read_scene(path: Path):
    """(tf, scene, static, transitions): lists of (log time, decoded message) in log order."""
    tf, scene, static, transitions = [], [], [], []
    decoders = DecoderFactory()
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.topic == "/mission/transition":
                transitions.append((message.log_time, json.loads(message.data)))
                continue
            target = {sc.TF_TOPIC: tf, sc.SCENE_TOPIC: scene, sc.STATIC_TOPIC: static}.get(
                channel.topic
            )
            if target is not None:
                decode = decoders.decoder_for(channel.message_encoding, schema)
                target.append((message.log_time, decode(message.data)))
    return tf, scene, static, transitions


def frames_at(tf, t_ns: int) -> dict[str, Frame]:
    """Every frame's pose in NED from the latest transform of each frame at or before t."""
    latest: dict[str, tuple[str, np.ndarray, tuple]] = {}
    for log_time, msg in tf:
        if log_time > t_ns:
            break
        for x in msg.transforms:
            tr, r = x.translation, x.rotation
            latest[x.child_frame_id] = (
                x.parent_frame_id,
                np.array([tr.x, tr.y, tr.z]),
                (r.x, r.y, r.z, r.w),
            )
    frames = {sc.NED_FRAME: Frame(np.zeros(3), (0.0, 0.0, 0.0, 1.0))}
    for child, (parent, t, q) in latest.items():
        if parent == sc.NED_FRAME:
            frames[child] = Frame(t, q)
    return frames


def entities_at(updates, t_ns: int) -> dict[str, object]:
    """The entities alive at t after replaying `updates` (replace by id, delete by id)."""
    alive: dict[str, object] = {}
    for log_time, msg in updates:
        if log_time > t_ns:
            break
        for d in msg.deletions:
            if d.type == 1:  # ALL
                alive.clear()
            else:
                alive.pop(d.id, None)
        for e in msg.entities:
            alive[e.id] = e
    return alive


def _enu(p_ned) -> tuple[float, float, float]:
    return (p_ned[1], p_ned[0], -p_ned[2])


def _rgba(c) -> tuple[float, float, float, float]:
    return (c.r, c.g, c.b, max(c.a, 0.15))


def draw(ax, entities, frames) -> None:
    """Every primitive of `entities` whose frame is known, in ENU."""
    for e in entities.values():
        frame = frames.get(e.frame_id)
        if frame is None:
            continue

        def place(pose, p, frame=frame):
            local = Frame(
                np.array([pose.position.x, pose.position.y, pose.position.z]),
                (pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w),
            )
            return _enu(frame.apply(local.apply(p)))

        for cube in e.cubes:
            h = np.array([cube.size.x, cube.size.y, cube.size.z]) / 2
            corners = [place(cube.pose, h * (2 * np.array(s) - 1)) for s in np.ndindex(2, 2, 2)]
            for i, a in enumerate(np.ndindex(2, 2, 2)):
                for j, b in enumerate(np.ndindex(2, 2, 2)):
                    if i < j and sum(x != y for x, y in zip(a, b, strict=True)) == 1:
                        seg = np.array([corners[i], corners[j]]).T
                        ax.plot(*seg, color=_rgba(cube.color), lw=1.5)
        for sphere in e.spheres:
            p = place(sphere.pose, (0.0, 0.0, 0.0))
            ax.scatter(*p, color=_rgba(sphere.color), s=8)
        for line in e.lines:
            pts = np.array([place(line.pose, (p.x, p.y, p.z)) for p in line.points])
            if line.type == 2:  # LINE_LIST: pairs
                for k in range(0, len(pts) - 1, 2):
                    ax.plot(*pts[k : k + 2].T, color=_rgba(line.color), lw=1.0)
            else:
                width = 3.0 if e.id.startswith("cable") else 1.2
                ax.plot(*pts.T, color=_rgba(line.color), lw=width)
        for text in e.texts:
            ax.text(*place(text.pose, (0.0, 0.0, 0.0)), text.text, fontsize=8)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument(
        "--at",
        type=float,
        nargs=3,
        default=(-1.0, 5.2, 10.5),
        metavar="S",
        help="three instants, seconds after FOLLOW_TRAJ starts (default -1 5.2 10.5)",
    )
    args = ap.parse_args(argv)
    tf, scene, static, transitions = read_scene(args.log)
    follow = [t for t, m in transitions if m["to_state"] == "FOLLOW_TRAJ"]
    if not tf or not follow:
        print(f"{args.log}: no scene messages or no FOLLOW_TRAJ", file=sys.stderr)
        return 2
    fig = plt.figure(figsize=(15, 5.5))
    instants = [follow[0] + int(offset * 1e9) for offset in args.at]
    # one cube of axes for all three, around every frame drawn, so the motion shows
    points = np.array([_enu(f.t) for t in instants for f in frames_at(tf, t).values()])
    centre, half = (points.max(0) + points.min(0)) / 2, (points.max(0) - points.min(0)).max() / 2
    for k, (offset, t) in enumerate(zip(args.at, instants, strict=True)):
        state = max(((tt, m["to_state"]) for tt, m in transitions if tt <= t), default=(0, "?"))
        frames = frames_at(tf, t)
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        draw(ax, entities_at(static, t) | entities_at(scene, t), frames)
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
            setter(c - half - 0.3, c + half + 0.3)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_zlabel("up (m)")
        ax.set_title(f"FOLLOW_TRAJ {offset:+.1f} s ({state[1]})")
    fig.suptitle(f"{args.log.name}: /tf, /scene, /scene/static (cable colour: commanded tension)")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
