"""
make_bag: turn DAWN (or any folder of images, or a video file) into a standard rosbag2.

    make_bag ../shared/dawn data/dawn_bag --rate 10            # MCAP (default)
    make_bag ../shared/dawn data/dawn_sqlite --storage sqlite3 --limit 50
    make_bag ../shared/dawn data/dawn_odd_bag --split odd               # the held-out half only
    make_bag ../shared/video/solidWhiteRight.mp4 data/highway_bag
    make_bag ../shared/dawn data/dawn_jpeg_bag --compressed --jpeg-quality 90     # JPEG frames
    make_bag ../shared/dawn data/dawn_odd_clips --split odd --clip-seconds 1 --rate 10 --compressed  # video

Topics: /camera/image_raw (sensor_msgs/Image, bgr8), /dawn/ground_truth (cadenet_msgs/DetectionArray,
stream "ground_truth") and /dawn/weather (cadenet_msgs/WeatherState, SOURCE_GROUND_TRUTH) for
annotated inputs; every message's header.stamp equals its bag time, frames 1/rate apart. With ``--compressed`` the
frames are sensor_msgs/CompressedImage on /camera/image_raw/compressed (image_transport's naming), JPEG at
``--jpeg-quality`` (``--compression png``: lossless PNG); run the nodes with ``camera_transport:=compressed``.
Images that cannot be decoded are reported and skipped; truncated JPEGs that still decode
(DAWN's snow_storm-376.jpg) are reported and kept.

With ``--clip-seconds S`` (images only) every still becomes a clip of round(S * rate) frames of a camera
driving forward over it (:mod:`cadenet_bag.moving_clips`: a crop that zooms in by ``--clip-zoom``, drifts by up
to ``--clip-pan``, shakes, with sensor noise ``--clip-noise``), the ground truth moved with the crop; frame k of
still NAME is ``NAME#k`` (three digits) in the manifest. Each still's clip is drawn from its own generator,
``default_rng([--seed, still index])``, so a clip does not depend on the others.
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import pathlib
import shutil
import sys
import time

import cv2
import numpy as np
from tqdm import tqdm

from cadenet_bag.bagio import BagWriter, CAMERA_TOPIC, STORAGES
from cadenet_bag.moving_clips import ClipMotion, frames_per_clip, moving_clip
from cadenet_common.conditions import CONDITIONS
from cadenet_datasets.dawn import is_truncated_jpeg, iter_samples, load_image, split_samples, SPLITS

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm")
MANIFEST = "cadenet_manifest.json"


def _video_frames(path: pathlib.Path, limit: int | None):
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise ValueError(f"cannot open video {path}")
    index = 0
    try:
        while limit is None or index < limit:
            ok, frame = capture.read()
            if not ok:
                break
            yield f"{path.stem}-{index:06d}", frame, None, None
            index += 1
    finally:
        capture.release()


def _image_frames(root: pathlib.Path, limit: int | None, report, split: str = "all", per_condition: int = 0,
                  clip: ClipMotion | None = None, rate: float = 10.0, seed: int = 0):
    """Yield (name, image, ground truth, condition) per frame: one per still, or a clip of each with ``clip``."""
    samples = list(iter_samples(root))
    if per_condition > 0:  # the first N of each condition, before the split (as seed_sed --limit)
        seen = {}
        samples = [s for s in samples if seen.setdefault(s.condition, []).append(s) or
                   len(seen[s.condition]) <= per_condition]
    samples = split_samples(samples, split)
    if limit is not None:
        samples = samples[:limit]
    for still_index, sample in enumerate(tqdm(samples, desc="make_bag", unit="clip" if clip else "img")):
        try:
            image = load_image(sample.image_path)
        except ValueError as error:
            report["skipped"].append({"image": str(sample.image_path), "reason": str(error)})
            continue
        if is_truncated_jpeg(sample.image_path):
            report["decoded_with_warning"].append(
                {"image": str(sample.image_path), "reason": "truncated JPEG (no end marker); "
                 "decoded, missing rows filled by the decoder"})
        annotated = sample.condition in CONDITIONS
        ground_truth, condition = (sample.ground_truth, sample.condition) if annotated else (None, None)
        if clip is None:
            yield sample.name, image, ground_truth, condition
            continue
        # The index in the selected list, not among the decoded ones: a skipped image changes no other clip.
        rng = np.random.default_rng([seed, still_index])
        for k, (frame, frame_truth) in enumerate(moving_clip(image, ground_truth, clip, rate, rng)):
            yield f"{sample.name}#{k:03d}", frame, frame_truth, condition


def _clip_motion(args) -> ClipMotion | None:
    """Return the clips' motion of the options, None without clips; raises ValueError for a bad option."""
    if args.clip_seconds < 0:
        raise ValueError(f"--clip-seconds must be >= 0 (0 = one frame per still), got {args.clip_seconds}")
    if args.clip_seconds == 0:
        return None
    return ClipMotion(seconds=args.clip_seconds, zoom=args.clip_zoom, pan=args.clip_pan, shake=args.clip_shake,
                      noise=args.clip_noise, min_visible=args.clip_min_visible)


def _fingerprint(args) -> str:
    source = pathlib.Path(args.input).resolve()
    clip = _clip_motion(args)  # only with clips on, so bags made before clips existed keep their fingerprints
    if source.is_dir():
        entries = sorted(str(p.relative_to(source)) + str(p.stat().st_size)
                         for p in source.rglob("*") if p.is_file())
    else:
        entries = [str(source.stat().st_size)]
    key = json.dumps([str(source), entries, args.rate, args.storage, args.limit, args.frame_id,
                      args.start_time] + ([args.split, args.per_condition]
                                          if args.split != "all" or args.per_condition else []) +
                     ([args.compression, args.jpeg_quality] if args.compressed else []) +
                     ([dataclasses.asdict(clip), args.seed] if clip is not None else []))
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="make_bag", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("input", help="DAWN root, a folder of images, or a video file")
    parser.add_argument("output", help="bag folder to create")
    parser.add_argument("--rate", type=float, default=10.0, help="frames per second of bag time (10)")
    parser.add_argument("--storage", choices=sorted(STORAGES), default="mcap")
    parser.add_argument("--limit", type=int, default=None,
                        help="at most N frames (images: N stills; with --clip-seconds, N clips)")
    parser.add_argument("--frame-id", default="camera", help="header.frame_id (camera)")
    parser.add_argument("--start-time", type=float, default=1_700_000_000.0,
                        help="stamp of the first frame, s since the epoch")
    parser.add_argument("--camera-topic", default=CAMERA_TOPIC)
    parser.add_argument("--split", choices=SPLITS, default="all",
                        help="images only: every image, or the even-index (tuning) / odd-index (held-out) half of "
                             "each condition, sorted by file name")
    parser.add_argument("--per-condition", type=int, default=0,
                        help="images only: the first N images of each condition (before --split; 0 = all)")
    parser.add_argument("--compressed", action="store_true",
                        help="write sensor_msgs/CompressedImage frames on <camera-topic>/compressed, not raw bgr8")
    parser.add_argument("--compression", choices=("jpeg", "png"), default="jpeg", help="with --compressed (jpeg)")
    parser.add_argument("--jpeg-quality", type=int, default=90, help="JPEG quality 1-100 with --compressed (90)")
    motion = ClipMotion()
    clips = parser.add_argument_group("moving-camera clips (images only; see cadenet_bag.moving_clips)")
    clips.add_argument("--clip-seconds", type=float, default=0.0,
                       help="turn every still into a clip of S s of camera time at --rate (0 = off: one frame "
                            "per still)")
    clips.add_argument("--clip-zoom", type=float, default=motion.zoom,
                       help=f"the last frame shows 1/zoom of the still per side ({motion.zoom})")
    clips.add_argument("--clip-pan", type=float, default=motion.pan,
                       help=f"largest lateral drift over a clip, a fraction of the width ({motion.pan})")
    clips.add_argument("--clip-shake", type=float, default=motion.shake,
                       help=f"std of the per-frame camera shake, px of the still ({motion.shake})")
    clips.add_argument("--clip-noise", type=float, default=motion.noise,
                       help=f"std of the per-frame sensor noise, 8-bit grey levels ({motion.noise})")
    clips.add_argument("--clip-min-visible", type=float, default=motion.min_visible,
                       help=f"keep a box while this share of it is in the frame ({motion.min_visible})")
    clips.add_argument("--seed", type=int, default=0, help="seed of the clips' motion and noise (0)")
    parser.add_argument("--skip-existing", action="store_true",
                        help="do nothing if OUTPUT was made from the same input and options")
    parser.add_argument("--force", action="store_true", help="replace OUTPUT if it exists")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    source = pathlib.Path(args.input)
    output = pathlib.Path(args.output)
    if not source.exists():
        print(f"make_bag: input {source} does not exist (DAWN lives in ../shared/dawn; "
              f"set DAWN=/path for another copy)", file=sys.stderr)
        return 2
    if args.rate <= 0:
        print(f"make_bag: --rate must be positive, got {args.rate}", file=sys.stderr)
        return 2
    if not 1 <= args.jpeg_quality <= 100:
        print(f"make_bag: --jpeg-quality must be in 1-100, got {args.jpeg_quality}", file=sys.stderr)
        return 2
    try:
        clip = _clip_motion(args)
    except ValueError as error:
        print(f"make_bag: {error}", file=sys.stderr)
        return 2
    is_video = source.is_file() and source.suffix.lower() in VIDEO_SUFFIXES
    if clip is not None and is_video:
        print("make_bag: --clip-seconds makes clips of still images; a video input already moves", file=sys.stderr)
        return 2
    fingerprint = _fingerprint(args)
    manifest_path = output / MANIFEST
    if output.exists():
        if args.skip_existing and manifest_path.is_file() and \
                json.loads(manifest_path.read_text()).get("fingerprint") == fingerprint:
            print(f"make_bag: {output} is up to date, skipping")
            return 0
        if not (args.force or args.skip_existing):
            print(f"make_bag: {output} exists; use --force to replace it", file=sys.stderr)
            return 2
        shutil.rmtree(output)
    output.parent.mkdir(parents=True, exist_ok=True)

    report = {"skipped": [], "decoded_with_warning": []}
    if is_video:
        frames = tqdm(_video_frames(source, args.limit), desc="make_bag", unit="frame")
    elif source.is_dir():
        frames = _image_frames(source, args.limit, report, args.split, args.per_condition, clip, args.rate, args.seed)
    else:
        print(f"make_bag: {source} is neither a folder nor a video ({', '.join(VIDEO_SUFFIXES)})",
              file=sys.stderr)
        return 2

    period_ns = int(round(1e9 / args.rate))
    start_ns = int(round(args.start_time * 1e9))
    names = []
    began = time.perf_counter()
    with BagWriter(output, storage=args.storage, camera_topic=args.camera_topic,
                   compression=args.compression if args.compressed else None, quality=args.jpeg_quality) as writer:
        for index, (name, image, ground_truth, condition) in enumerate(frames):
            writer.write_frame(image, start_ns + index * period_ns, args.frame_id, index,
                               ground_truth=ground_truth, condition=condition)
            names.append(name)
    for entry in report["skipped"]:
        print(f"make_bag: SKIPPED {entry['image']}: {entry['reason']}", file=sys.stderr)
    for entry in report["decoded_with_warning"]:
        print(f"make_bag: WARNING {entry['image']}: {entry['reason']}", file=sys.stderr)
    manifest = {"fingerprint": fingerprint, "input": str(source.resolve()), "split": args.split,
                "frames": len(names),
                "rate": args.rate, "storage": args.storage, "start_time_ns": start_ns,
                "compression": args.compression if args.compressed else None,
                "jpeg_quality": args.jpeg_quality if args.compressed and args.compression == "jpeg" else None,
                "period_ns": period_ns,
                "clip": None if clip is None else {**dataclasses.asdict(clip),
                                                   "frames_per_clip": frames_per_clip(clip, args.rate),
                                                   "seed": args.seed},
                "names": names, "counts": writer.counts, **report}
    manifest_path.write_text(json.dumps(manifest, indent=1))
    print(f"make_bag: wrote {len(names)} frames to {output} ({args.storage}) in "
          f"{time.perf_counter() - began:.1f} s; {len(report['skipped'])} skipped, "
          f"{len(report['decoded_with_warning'])} decoded with warnings")
    return 0 if names else 1


if __name__ == "__main__":
    sys.exit(main())
