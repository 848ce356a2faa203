"""
benchmark_compressed: what compressed camera frames cost each node against raw ones, and what they save on disk.

    benchmark_compressed                                   # 100 DAWN images (../shared/dawn), JPEG at 90
    benchmark_compressed --input ../shared/video/test_video.mp4 --limit 0 --jpeg-quality 80

Writes the same frames three times with make_bag (raw bgr8, JPEG at ``--jpeg-quality``, PNG) and prints their
sizes, per frame and for the whole input (``--limit 0``: every frame; else scaled up to the input's frame count,
marked as such). Then times, per frame on one core (``cv2.setNumThreads(1)``: each node has one), what a camera
node does with a frame from its serialised bytes to the 8-bit BGR its algorithm takes, with the nodes' own code
(FrameIntake.accept, then image_to_bgr8): raw (bgr8 read in place, no copy), JPEG, PNG; and the JPEG encode the
Foxglove bridge pays for a raw camera (a compressed one passes through). Per node it prints when the node
converts a frame and the extra milliseconds of CPU per second of a 10 fps camera that JPEG input costs it over raw
(the safety, quality and overlay nodes convert only the frames they work on, the experience node every frame it
receives). The median over the frames; the machine's other load makes single numbers noisy, ratios less so.
Writes ``benchmark_compressed.json`` and a bar chart to ``--output`` (results/benchmark_compressed).
"""
from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile
import time
from types import SimpleNamespace

import cv2
import numpy as np

from cadenet_common.compressed_image import encode_compressed
from cadenet_common.image_conversion import image_to_bgr8
from cadenet_common.shared_data import shared_dir
from cadenet_evaluation.results import write_json_and_figure

KINDS = ("raw", "jpeg", "png")
# node -> (when it converts a frame to BGR, frames converted per second of a 10 fps camera at most)
NODES = {
    "safety_node": ("each frame it processes (the newest, on its worker)", 10.0),
    "quality_node": ("each frame it processes (about every third here)", 10.0 / 3),
    "experience_node": ("every frame it receives (its frame memory), in the callback", 10.0),
    "overlay_node": ("each frame it draws (rate 5 by default)", 5.0),
}


def bag_bytes(bag: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in bag.iterdir() if p.is_file())


def camera_payloads(bag: pathlib.Path) -> list[bytes]:
    from cadenet_bag.bagio import BagReader

    with BagReader(bag) as reader:
        return [m.data for m in reader.messages(reader.camera_topics)]


def time_conversion(payloads: list[bytes], compressed: bool, repeat: int) -> np.ndarray:
    """Return the ms per frame of FrameIntake.accept + image_to_bgr8 on each serialised frame (best of ``repeat``)."""
    from cadenet_common.ros.node_tools import ErrorCounter, FrameIntake

    intake = FrameIntake(ErrorCounter(SimpleNamespace(error=print)), compressed=compressed)
    times = []
    for data in payloads:
        best = np.inf
        for _ in range(repeat):
            start = time.perf_counter()
            frame = intake.accept(data)
            image_to_bgr8(frame)
            best = min(best, time.perf_counter() - start)
        times.append(best * 1e3)
    if intake.bad:
        raise RuntimeError(f"{intake.bad} frames refused: {dict(intake.errors)}")
    return np.array(times)


def time_encode(payloads: list[bytes], quality: int, repeat: int) -> np.ndarray:
    """Return the ms per frame of the JPEG encode of a raw frame (the Foxglove bridge's raw camera path)."""
    from cadenet_common.cdr import image_fields

    times = []
    for data in payloads:
        bgr = image_to_bgr8(image_fields(data))
        best = np.inf
        for _ in range(repeat):
            start = time.perf_counter()
            encode_compressed(bgr, "jpeg", quality)
            best = min(best, time.perf_counter() - start)
        times.append(best * 1e3)
    return np.array(times)


def input_frames(source: pathlib.Path) -> int:
    """Return how many frames make_bag would write of the whole input."""
    if source.is_dir():
        from cadenet_datasets.dawn import iter_samples

        return sum(1 for _ in iter_samples(source))
    capture = cv2.VideoCapture(str(source))
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    capture.release()
    return count


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="benchmark_compressed", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--input", type=pathlib.Path, default=shared_dir() / "dawn",
                        help="DAWN root, a folder of images or a video (make_bag's input)")
    parser.add_argument("--limit", type=int, default=100, help="frames to write and time (0 = all)")
    parser.add_argument("--jpeg-quality", type=int, default=90)
    parser.add_argument("--repeat", type=int, default=3, help="timings per frame; the best counts (3)")
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results/benchmark_compressed"))
    return parser


def main(argv=None) -> int:
    from cadenet_bag.make_bag import main as make_bag

    args = build_parser().parse_args(argv)
    if not args.input.exists():
        print(f"benchmark_compressed: {args.input} does not exist", file=sys.stderr)
        return 2
    cv2.setNumThreads(1)
    available = input_frames(args.input)
    sizes, timings = {}, {}
    with tempfile.TemporaryDirectory(prefix="benchmark_compressed_") as scratch:
        for kind in KINDS:
            bag = pathlib.Path(scratch) / kind
            extra = [] if kind == "raw" else ["--compressed", "--compression", kind, "--jpeg-quality",
                                              str(args.jpeg_quality)]
            limit = ["--limit", str(args.limit)] if args.limit else []
            if make_bag([str(args.input), str(bag), *limit, *extra]) != 0:
                print(f"benchmark_compressed: make_bag could not write the {kind} bag", file=sys.stderr)
                return 1
            payloads = camera_payloads(bag)
            sizes[kind] = {"bytes": bag_bytes(bag), "frames": len(payloads),
                           "frame_bytes_median": float(np.median([len(p) for p in payloads]))}
            timings[kind] = time_conversion(payloads, kind != "raw", args.repeat)
            if kind == "raw":
                timings["jpeg_encode"] = time_encode(payloads[:50], 80, args.repeat)
    frames = sizes["raw"]["frames"]
    scale = available / frames if available and not (args.limit == 0 or frames >= available) else 1.0
    median = {kind: float(np.median(values)) for kind, values in timings.items()}
    p95 = {kind: float(np.percentile(values, 95)) for kind, values in timings.items()}
    width = max(len(n) for n in NODES)
    print(f"\nbenchmark_compressed: {frames} frames of {args.input} (JPEG quality {args.jpeg_quality}), one core")
    print("  bag sizes" + (f" (x{scale:.2f}: scaled to the input's {available} frames)" if scale != 1.0 else ""))
    for kind in KINDS:
        total = sizes[kind]["bytes"] * scale
        ratio = f"{sizes['raw']['bytes'] / sizes[kind]['bytes']:5.1f}x smaller than raw" if kind != "raw" else ""
        per_frame = sizes[kind]["frame_bytes_median"] / 1024
        print(f"    {kind:<5} {total / 2**20:9.1f} MiB  {per_frame:8.1f} KiB/frame  {ratio}")
    print("  serialised frame -> BGR (FrameIntake.accept + image_to_bgr8), ms per frame, median (p95)")
    for kind in KINDS:
        print(f"    {kind:<5} {median[kind]:6.2f} ({p95[kind]:.2f})")
    print(f"    JPEG encode of a raw frame (foxglove_bridge, raw camera): {median['jpeg_encode']:.2f} "
          f"({p95['jpeg_encode']:.2f})")
    print("  per node: extra CPU of JPEG input over raw, at a 10 fps camera")
    per_node = {}
    for node, (when, rate) in NODES.items():
        extra = (median["jpeg"] - median["raw"]) * rate
        per_node[node] = {"converts": when, "conversions_per_s": rate, "raw_ms": median["raw"],
                          "jpeg_ms": median["jpeg"], "png_ms": median["png"], "extra_ms_per_s": extra}
        print(f"    {node:<{width}}  +{median['jpeg'] - median['raw']:.2f} ms a frame, {rate:4.1f} frames/s "
              f"-> +{extra:5.1f} ms/s ({extra / 10:.1f} % of a core); {when}")
    per_node["foxglove_bridge"] = {"converts": "nothing with compressed input (passed through); a raw camera is "
                                   "JPEG-encoded per streamed frame", "jpeg_encode_ms": median["jpeg_encode"]}
    print(f"    {'foxglove_bridge':<{width}}  compressed input passes through (0 ms); a raw camera costs it "
          f"{median['jpeg_encode']:.2f} ms a frame to encode")
    result = {"input": str(args.input), "frames": frames, "jpeg_quality": args.jpeg_quality, "size_scale": scale,
              "bag_sizes": sizes, "conversion_ms_median": median, "conversion_ms_p95": p95, "per_node": per_node}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (left, right) = plt.subplots(1, 2, figsize=(9, 3.5))
    left.bar(KINDS, [sizes[k]["bytes"] * scale / 2**20 for k in KINDS], color=["grey", "tab:blue", "tab:green"])
    left.set_ylabel("bag size, MiB")
    right.bar(list(KINDS) + ["jpeg encode"], [median[k] for k in KINDS] + [median["jpeg_encode"]],
              color=["grey", "tab:blue", "tab:green", "tab:orange"])
    right.set_ylabel("ms per frame, one core")
    figure.suptitle(f"{frames} frames, JPEG quality {args.jpeg_quality}")
    figure.tight_layout()
    json_path, png_path = write_json_and_figure(args.output, "benchmark_compressed", result, figure)
    print(f"  wrote {json_path} and {png_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
