"""
render_tracks: a video of /cadenet/tracks over the camera frames, from a bag or a dash-cam clip run through the graph.

    render_tracks ../shared/video/solidWhiteRight.mp4                  # -> results/render_tracks/solidWhiteRight.mp4
    render_tracks data/dawn_odd_bag --limit 60 --gif                   # the first 60 frames of a bag, as a GIF too
    render_tracks clip.mp4 --rate 10 --stills 4 -p tracker_node:late_fusion:=projection
    render_tracks data/dawn_odd_bag --limit 60 --mcap                  # ... and an MCAP to open in Foxglove
    render_tracks data/dawn_odd_bag --limit 20 --overlay               # ... and overlay_node's live image, as a PNG

A video file is first turned into a bag (``make_bag``, ``--rate`` frames per second of bag time). The real nodes
(safety_node, quality_node, tracker_node: ``--nodes``) run as processes on the bag played at its real rate; every
TrackArray is recorded and drawn on the frame it was stamped with: each track's box in a colour of its own id, its
id, class and confidence, and the stream that last updated it (S: safety, Q: quality, S+Q: both in one update;
``coasting`` when no detection came at this stamp), the safety detections as thin grey boxes, and per frame the
counts (tracks, late quality detections fused, scene changes). Writes an MP4 (and with ``--gif`` a GIF), and
``--stills`` evenly spaced PNG frames to look at, under ``results/render_tracks/``. With ``--mcap``, also
``<name>.mcap`` with the Foxglove bridge's channels (cadenet_visualization.foxglove_streams: the camera as JPEG, the
tracks, the safety and quality detections as ImageAnnotations, the weather), which Foxglove opens as a recording.
With ``--overlay`` overlay_node runs too, and the /cadenet/debug/tracks image it published for the frame with the
most tracks is written as ``<name>_overlay.png`` (what RViz and rqt show). A bag of compressed frames
(``make_bag --compressed``) runs the nodes with ``camera_transport:=compressed``.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import sys
import tempfile
import threading

import cv2
import numpy as np

from cadenet_common.image_conversion import image_to_bgr8, is_compressed
from cadenet_evaluation.graph_replay import replay
from cadenet_visualization.overlay import draw_overlay, LEGEND

NODES = ("safety_node", "quality_node", "tracker_node")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm")


class TrackRecorder:
    """An rclpy node keeping every TrackArray, DetectionArray, CameraMotion and WeatherState of the graph, by stamp."""

    def __init__(self):
        from cadenet_msgs.msg import CameraMotion, DetectionArray, TrackArray, WeatherState
        from rclpy.node import Node
        from sensor_msgs.msg import Image

        from cadenet_common.ros import topics
        from cadenet_common.ros.conversions import stamp_to_nanoseconds
        from cadenet_common.ros.qos import BEST_EFFORT_QOS, LATCHED_QOS, RELIABLE_QOS, VIEWER_QOS

        self.tracks, self.safety, self.motion, self.quality, self.weather = {}, {}, {}, {}, {}
        self.overlays = {}  # overlay_node's images, when it runs
        self.lock = threading.Lock()
        self.node = Node("cadenet_track_recorder")

        def keep(store):
            def callback(msg):
                with self.lock:
                    store[stamp_to_nanoseconds(msg.header.stamp)] = msg
            return callback

        self.node.create_subscription(TrackArray, topics.TRACKS, keep(self.tracks), RELIABLE_QOS)
        self.node.create_subscription(DetectionArray, topics.SAFETY_DETECTIONS, keep(self.safety), RELIABLE_QOS)
        self.node.create_subscription(CameraMotion, topics.CAMERA_MOTION, keep(self.motion), RELIABLE_QOS)
        self.node.create_subscription(DetectionArray, topics.QUALITY_DETECTIONS, keep(self.quality), BEST_EFFORT_QOS)
        self.node.create_subscription(WeatherState, topics.WEATHER, keep(self.weather), LATCHED_QOS)
        self.node.create_subscription(Image, topics.DEBUG_TRACKS, keep(self.overlays), VIEWER_QOS)

    def quality_labels(self) -> dict:
        """Return how many boxes of the quality arrays had each Detection.stream label."""
        from collections import Counter

        from cadenet_common.detections import STREAM_NAMES

        counts = Counter(STREAM_NAMES.get(d.stream, str(d.stream)) for msg in self.quality.values()
                         for d in msg.detections)
        return dict(counts)


def record_graph(bag: pathlib.Path, nodes: list, overrides: list, domain_id: int, log_dir: pathlib.Path,
                 frames: int, duration: float = 0.0) -> TrackRecorder:
    """Run the real nodes on the bag (played at its rate) and return what they published."""
    holder = {}

    def make():
        holder["recorder"] = TrackRecorder()
        return holder["recorder"].node

    _, code = replay(bag, nodes, overrides, domain_id, log_dir, make,
                     lambda: len(holder["recorder"].tracks) if holder else 0, frames, duration=duration)
    if code != 0:
        raise RuntimeError(f"the graph stopped with exit code {code}; see {log_dir}")
    return holder["recorder"]


def draw_frame(bgr: np.ndarray, tracks, safety, motion, index: int) -> np.ndarray:
    """Return the frame with the safety boxes (thin grey), the tracks (cadenet_visualization.overlay) and the status."""
    shown = tracks.tracks if tracks is not None else []
    status = f"frame {index}  tracks {len(shown)}"
    if tracks is not None:
        status += f"  late quality fused {tracks.late_detections_fused}"
    else:
        status += "  (no TrackArray: the safety stream skipped this frame)"
    if motion is not None:
        affine = np.asarray(motion.affine, np.float64).reshape(2, 3)
        centre = np.array([bgr.shape[1] / 2, bgr.shape[0] / 2])
        dx, dy = affine[:, :2] @ centre + affine[:, 2] - centre
        scale = float(np.sqrt(abs(np.linalg.det(affine[:, :2]))))
        if motion.scene_change:
            status += "  SCENE CHANGE"
        elif motion.valid:
            status += f"  camera: centre ({dx:+.1f}, {dy:+.1f}) px, scale {scale:.3f}"
        else:
            status += "  camera motion unknown"
    return draw_overlay(bgr, shown, safety.detections if safety is not None else [],
                        [status, LEGEND + "  grey: safety detections"])


def bag_messages(bag: pathlib.Path):
    """Yield (stamp ns, message) of the bag's camera frames (Image or CompressedImage), in order."""
    from cadenet_bag.bagio import BagReader

    with BagReader(bag) as reader:
        for _, _, msg in reader.decoded(reader.camera_topics[:1]):
            yield msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, msg


def bag_frames(bag: pathlib.Path):
    """Yield (stamp ns, bgr) of the bag's camera frames, in order."""
    for stamp, msg in bag_messages(bag):
        yield stamp, image_to_bgr8(msg)


def camera_frame_count(bag: pathlib.Path) -> int:
    from cadenet_bringup.demo import camera_frame_count as count

    return count(str(bag))


def write_overlay_still(recorder: TrackRecorder, path: pathlib.Path) -> pathlib.Path | None:
    """
    Write overlay_node's image of the frame with the most tracks as a PNG; None if it published none.

    Frames after the first weather estimate come first (their status band shows it), then the most tracks, then the
    latest frame.
    """
    if not recorder.overlays:
        return None
    first_weather = min(recorder.weather, default=None)

    def rank(stamp):
        tracks = len(recorder.tracks[stamp].tracks) if stamp in recorder.tracks else -1
        return first_weather is not None and stamp > first_weather, tracks, stamp

    stamp = max(recorder.overlays, key=rank)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), image_to_bgr8(recorder.overlays[stamp]))
    return path


def write_mcap(bag: pathlib.Path, recorder: TrackRecorder, path: pathlib.Path, total: int,
               jpeg_quality: int = 80) -> pathlib.Path:
    """
    Write the bag's frames and what the graph published as the Foxglove bridge's channels, each at its stamp.

    A compressed frame goes in as it is in the bag, a raw one as JPEG; the tracks, safety and quality arrays at
    their source frame's stamp, the weather at the stamp of the frame it was estimated from.
    """
    import foxglove

    from cadenet_common.compressed_image import check_compressed
    from cadenet_visualization.foxglove_streams import FoxgloveStreams

    path.parent.mkdir(parents=True, exist_ok=True)
    context = foxglove.Context()
    writer = foxglove.open_mcap(path, allow_overwrite=True, context=context)
    streams = FoxgloveStreams(context, jpeg_quality)
    try:
        for index, (stamp, msg) in enumerate(bag_messages(bag)):
            if index >= total:
                break
            if is_compressed(msg):
                streams.log_frame(stamp, msg.header.frame_id, compressed=bytes(msg.data),
                                  kind=check_compressed(msg.data).kind)
            else:
                streams.log_frame(stamp, msg.header.frame_id, bgr=image_to_bgr8(msg))
            if stamp in recorder.tracks:
                streams.log_tracks(recorder.tracks[stamp].tracks, stamp)
            for stream, arrays in (("safety", recorder.safety), ("quality", recorder.quality)):
                if stamp in arrays:
                    streams.log_detections(stream, arrays[stamp].detections, stamp)
            if stamp in recorder.weather:
                streams.log_weather(recorder.weather[stamp], stamp)
    finally:
        writer.close()
    return path


def bag_rate(bag: pathlib.Path, frames: int) -> float:
    from cadenet_bag.bagio import BagReader

    with BagReader(bag) as reader:
        duration = reader.duration / 1e9
    return (frames - 1) / duration if frames > 1 and duration > 0 else 10.0


def write_outputs(bag: pathlib.Path, recorder: TrackRecorder, output: pathlib.Path, name: str, fps: float,
                  gif: bool, stills: int, total: int, width: int) -> list:
    """Draw every frame; write <name>.mp4 (and .gif, stills); return the paths written."""
    output.mkdir(parents=True, exist_ok=True)
    mp4 = output / f"{name}.mp4"
    writer, gif_frames, written = None, [], []
    keep_still = set(np.linspace(0, total - 1, stills).round().astype(int).tolist()) if stills and total else set()
    for index, (stamp, bgr) in enumerate(bag_frames(bag)):
        if index >= total:
            break
        frame = draw_frame(bgr, recorder.tracks.get(stamp), recorder.safety.get(stamp), recorder.motion.get(stamp),
                           index)
        if width and frame.shape[1] > width:
            frame = cv2.resize(frame, (width, int(round(frame.shape[0] * width / frame.shape[1]))),
                               interpolation=cv2.INTER_AREA)
        if writer is None:
            size = (frame.shape[1], frame.shape[0])
            writer = cv2.VideoWriter(str(mp4), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
            if not writer.isOpened():
                raise RuntimeError(f"OpenCV cannot write {mp4} (no mp4v encoder)")
        elif (frame.shape[1], frame.shape[0]) != size:  # a new frame size (DAWN's stills differ): letterbox
            frame = letterbox(frame, size)
        writer.write(frame)
        if gif:
            small = cv2.resize(frame, (480, int(round(frame.shape[0] * 480 / frame.shape[1]))),
                               interpolation=cv2.INTER_AREA)
            gif_frames.append(small[:, :, ::-1])
        if index in keep_still:
            still = output / f"{name}_frame{index:04d}.png"
            cv2.imwrite(str(still), frame)
            written.append(still)
    if writer is not None:
        writer.release()
        written.insert(0, mp4)
    if gif and gif_frames:
        from PIL import Image

        images = [Image.fromarray(np.ascontiguousarray(f)) for f in gif_frames]
        path = output / f"{name}.gif"
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
        written.insert(1, path)
    return written


def letterbox(frame: np.ndarray, size: tuple) -> np.ndarray:
    """Return ``frame`` scaled into ``size`` (width, height), black borders around."""
    width, height = size
    factor = min(width / frame.shape[1], height / frame.shape[0])
    resized = cv2.resize(frame, (max(1, int(frame.shape[1] * factor)), max(1, int(frame.shape[0] * factor))),
                         interpolation=cv2.INTER_AREA)
    out = np.zeros((height, width, 3), np.uint8)
    y, x = (height - resized.shape[0]) // 2, (width - resized.shape[1]) // 2
    out[y:y + resized.shape[0], x:x + resized.shape[1]] = resized
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="render_tracks", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("input", type=pathlib.Path, help="a rosbag2 folder (make_bag writes one) or a video file")
    parser.add_argument("--rate", type=float, default=10.0, help="video input: frames per second of bag time")
    parser.add_argument("--limit", type=int, default=0, help="the first N frames only (0 = all)")
    parser.add_argument("--nodes", default=",".join(NODES), help="graph nodes to start (comma-separated)")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NODE:KEY:=VALUE",
                        help="parameter override for one node")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results/render_tracks"))
    parser.add_argument("--name", default=None, help="output file name (default: the input's)")
    parser.add_argument("--gif", action="store_true", help="also write a GIF (480 px wide)")
    parser.add_argument("--stills", type=int, default=3, help="evenly spaced PNG frames to write (0 = none)")
    parser.add_argument("--width", type=int, default=1280, help="scale the video down to this width (0 = as is)")
    parser.add_argument("--overlay", action="store_true", help="also run overlay_node and write its image of the "
                        "frame with the most tracks as <name>_overlay.png")
    parser.add_argument("--mcap", action="store_true", help="also write <name>.mcap with the Foxglove bridge's "
                        "channels (open it in Foxglove)")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    name = args.name or args.input.stem
    with tempfile.TemporaryDirectory(prefix="render_tracks_") as scratch:
        bag = args.input
        if args.input.suffix.lower() in VIDEO_SUFFIXES:
            from cadenet_bag.make_bag import main as make_bag

            bag = pathlib.Path(scratch) / "bag"
            argv_bag = [str(args.input), str(bag), "--rate", str(args.rate)] + \
                (["--limit", str(args.limit)] if args.limit else [])
            if make_bag(argv_bag) != 0:
                print(f"render_tracks: make_bag could not read {args.input}", file=sys.stderr)
                return 2
        elif not (bag / "metadata.yaml").is_file():
            print(f"render_tracks: {bag} is neither a video file nor a rosbag2 folder", file=sys.stderr)
            return 2
        total = camera_frame_count(bag)
        fps = bag_rate(bag, total)
        duration = 0.0
        if args.limit and args.limit < total:  # a bag: play (and draw) its first frames only
            total, duration = args.limit, (args.limit - 0.5) / fps
        nodes = [n for n in args.nodes.split(",") if n]
        overrides = list(args.param)
        if args.overlay:  # every track array drawn: the still is chosen afterwards
            nodes.append("overlay_node")
            overrides.append("overlay_node:rate:=100.0")
        recorder = record_graph(bag, nodes, overrides, args.domain_id, args.output / "logs" / name, total, duration)
        paths = write_outputs(bag, recorder, args.output, name, fps, args.gif, args.stills, total, args.width)
        if args.mcap:
            paths.append(write_mcap(bag, recorder, args.output / f"{name}.mcap", total))
        if args.overlay:
            still = write_overlay_still(recorder, args.output / f"{name}_overlay.png")
            paths.append(still or "no overlay image (overlay_node published none; see its log)")
    ids = {t.id for array in recorder.tracks.values() for t in array.tracks}
    fused = sum(array.late_detections_fused for array in recorder.tracks.values())
    print(f"render_tracks: {total} frames, {len(recorder.tracks)} track arrays, {len(ids)} track ids; "
          f"{len(recorder.quality)} quality arrays (boxes by label: {recorder.quality_labels()}), {fused} late "
          "detections fused (a republished safety box is never fused again); wrote " + ", ".join(str(p) for p in paths))
    return 0


if __name__ == "__main__":
    sys.exit(main())
