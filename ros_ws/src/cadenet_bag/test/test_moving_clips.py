"""Moving-camera clips of stills: windows, rendering, ground truth carried with the crop, and make_bag --clip-*."""
import argparse
import json
import pathlib

import cv2
import numpy as np
import pytest

from cadenet_bag.bagio import BagReader
from cadenet_bag.make_bag import _fingerprint, build_parser, main as make_bag
from cadenet_bag.moving_clips import (ClipMotion, crop_windows, frames_per_clip, moving_clip, render_frame,
                                      transform_ground_truth, window_affine)
from cadenet_common.detections import Detections, STREAM_GROUND_TRUTH

WIDTH, HEIGHT = 160, 120
STILL = ClipMotion(shake=0.0, pan=0.0, noise=0.0)  # a pure zoom about the centre


def _truth(boxes, class_ids=None) -> Detections:
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    class_ids = np.arange(len(boxes)) if class_ids is None else class_ids
    return Detections(boxes=boxes, scores=np.linspace(0.5, 1.0, len(boxes)), class_ids=class_ids,
                      streams=STREAM_GROUND_TRUTH)


def _clip_truths(truth: Detections, motion: ClipMotion, frames: int, seed: int = 0) -> list[Detections]:
    windows = crop_windows(motion, WIDTH, HEIGHT, frames, np.random.default_rng(seed))
    return [transform_ground_truth(truth, window_affine(w, WIDTH, HEIGHT), WIDTH, HEIGHT, motion) for w in windows]


def test_frames_per_clip_follows_camera_time():
    motion = ClipMotion(seconds=1.0)
    assert frames_per_clip(motion, 10) == 10 and frames_per_clip(motion, 30) == 30
    assert frames_per_clip(ClipMotion(seconds=0.3), 10) == 3
    assert frames_per_clip(ClipMotion(seconds=0.01), 10) == 1  # never an empty clip


def test_first_window_is_the_still_and_the_last_is_one_over_zoom_per_side():
    motion = ClipMotion(zoom=1.25, shake=0.0, pan=0.0)
    windows = crop_windows(motion, WIDTH, HEIGHT, 10, np.random.default_rng(0))
    assert windows.shape == (10, 4) and windows.dtype == np.float64
    np.testing.assert_allclose(windows[0], [0, 0, WIDTH, HEIGHT])
    last_w, last_h = WIDTH / 1.25, HEIGHT / 1.25
    np.testing.assert_allclose(windows[-1], [(WIDTH - last_w) / 2, (HEIGHT - last_h) / 2, last_w, last_h])
    assert np.all(np.diff(windows[:, 2]) < 0), "the crop shrinks every frame: driving forward"
    # Shake and drift move the crop but the first frame is still the whole still (shifted back inside it).
    shaken = crop_windows(ClipMotion(shake=5.0, pan=0.3), WIDTH, HEIGHT, 10, np.random.default_rng(1))
    np.testing.assert_allclose(shaken[0], [0, 0, WIDTH, HEIGHT])


def test_windows_always_lie_inside_the_still_with_the_zoom_law_size():
    for seed in range(200):
        rng = np.random.default_rng(seed)
        motion = ClipMotion(seconds=rng.uniform(0.1, 3), zoom=rng.uniform(1, 3), pan=rng.uniform(0, 0.49),
                            shake=rng.uniform(0, 20), noise=0.0)
        width, height = int(rng.integers(16, 400)), int(rng.integers(16, 400))
        frames = int(rng.integers(1, 40))
        windows = crop_windows(motion, width, height, frames, rng)
        x0, y0, w, h = windows.T
        assert np.all(x0 >= 0) and np.all(y0 >= 0), seed
        assert np.all(x0 + w <= width + 1e-9) and np.all(y0 + h <= height + 1e-9), seed
        u = np.arange(frames) / max(1, frames - 1)
        np.testing.assert_allclose(w, width / (1 + (motion.zoom - 1) * u))  # shifted, never shrunk
        np.testing.assert_allclose(w / h, width / height)


def test_a_centred_box_stays_centred_and_grows_by_the_zoom():
    box = [WIDTH / 2 - 10, HEIGHT / 2 - 8, WIDTH / 2 + 10, HEIGHT / 2 + 8]
    truths = _clip_truths(_truth([box]), ClipMotion(zoom=1.25, shake=0.0, pan=0.0), 11)
    assert all(len(t) == 1 for t in truths)
    centres = np.concatenate([t.centres for t in truths])
    np.testing.assert_allclose(centres, np.tile([WIDTH / 2, HEIGHT / 2], (11, 1)), atol=1e-4)
    np.testing.assert_allclose(truths[0].boxes[0], box, atol=1e-4)
    widths = np.array([t.boxes[0, 2] - t.boxes[0, 0] for t in truths])
    np.testing.assert_allclose(widths[-1], 20 * 1.25, rtol=1e-5)
    assert np.all(np.diff(widths) > 0)


def test_a_box_near_the_edge_is_clipped_then_dropped_as_the_zoom_pushes_it_out():
    centred = [70, 50, 90, 70]
    # x in [130, 150] of 160, about the centre 80: it reaches the edge at scale 8/7, and is half out at 4/3.
    edge = [130, 50, 150, 70]
    motion = ClipMotion(zoom=2.0, shake=0.0, pan=0.0, min_visible=0.5)
    truths = _clip_truths(_truth([centred, edge], class_ids=[2, 7]), motion, 41)
    states = []
    for truth in truths:
        assert 2 in truth.class_ids  # the centred box is never lost
        assert np.all(truth.streams == STREAM_GROUND_TRUTH)
        assert np.all(truth.boxes[:, [0, 2]] >= 0) and np.all(truth.boxes[:, [0, 2]] <= WIDTH)
        if 7 not in truth.class_ids:
            states.append("dropped")
            continue
        x_max = truth.boxes[list(truth.class_ids).index(7), 2]
        states.append("clipped" if x_max == pytest.approx(WIDTH) else "inside")
    # One run of each, in that order: inside, then clipped to the frame, then dropped for good.
    runs = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    assert runs == ["inside", "clipped", "dropped"], states
    assert truths[-1].scores.tolist() == pytest.approx([0.5])  # the kept row's own score
    scale = 1 + np.arange(41) / 40  # zoom 2 over 41 frames
    visible = (WIDTH - ((130 - 80) * scale + 80)) / (20 * scale)
    np.testing.assert_array_equal(np.array(states) == "dropped", visible < 0.5)


def test_empty_ground_truth_passes_through():
    out = transform_ground_truth(Detections.empty(), window_affine([10, 10, 80, 60], WIDTH, HEIGHT),
                                 WIDTH, HEIGHT, ClipMotion())
    assert len(out) == 0 and out.boxes.shape == (0, 4)


def _square_image() -> tuple[np.ndarray, list]:
    image = np.full((HEIGHT, WIDTH, 3), 40, np.uint8)
    image[50:66, 70:92] = 250  # rows y 50-66, columns x 70-92: the box [70, 50, 92, 66]
    return image, [70, 50, 92, 66]


def test_the_rendered_square_lands_where_its_box_goes():
    image, box = _square_image()
    motion = ClipMotion(zoom=1.6, pan=0.2, shake=3.0, noise=0.0)
    windows = crop_windows(motion, WIDTH, HEIGHT, 12, np.random.default_rng(3))
    for window in windows:
        frame = render_frame(image, window, 0.0, np.random.default_rng(0))
        assert frame.shape == image.shape and frame.dtype == np.uint8
        truth = transform_ground_truth(_truth([box]), window_affine(window, WIDTH, HEIGHT), WIDTH, HEIGHT, motion)
        ys, xs = np.nonzero(frame[:, :, 0] > (40 + 250) / 2)  # half-maximum: the bilinear edge
        seen = [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
        np.testing.assert_allclose(seen, truth.boxes[0], atol=1.5)


def test_noise_zero_is_deterministic_and_noise_has_the_requested_std():
    image, _ = _square_image()
    window = [12.5, 7.25, 120.0, 90.0]
    clean = render_frame(image, window, 0.0, np.random.default_rng(1))
    np.testing.assert_array_equal(clean, render_frame(image, window, 0.0, np.random.default_rng(2)))
    grey = np.full((HEIGHT, WIDTH, 3), 128, np.uint8)  # mid-grey: no clipping at 0 or 255
    flat = render_frame(grey, window, 0.0, np.random.default_rng(0))
    for std in (2.0, 6.0):
        noisy = render_frame(grey, window, std, np.random.default_rng(4))
        difference = noisy.astype(np.float64) - flat
        assert difference.std() == pytest.approx(std, rel=0.1)
        assert abs(difference.mean()) < 0.1 * std


def test_the_same_seed_gives_the_same_clip():
    image, box = _square_image()
    truth = _truth([box])

    def clip(seed):
        return list(moving_clip(image, truth, ClipMotion(seconds=0.5), 10, np.random.default_rng(seed)))

    first, again, other = clip(5), clip(5), clip(6)
    assert len(first) == 5
    for (frame_a, truth_a), (frame_b, truth_b) in zip(first, again):
        np.testing.assert_array_equal(frame_a, frame_b)
        np.testing.assert_array_equal(truth_a.boxes, truth_b.boxes)
    assert not np.array_equal(first[-1][0], other[-1][0])
    assert all(t is None for _, t in moving_clip(image, None, ClipMotion(seconds=0.2), 10, np.random.default_rng(0)))


@pytest.mark.parametrize("bad", [{"seconds": 0}, {"seconds": float("nan")}, {"zoom": 0.9}, {"pan": 0.5},
                                 {"pan": -0.1}, {"shake": -1}, {"noise": -0.5}, {"min_visible": 0},
                                 {"min_visible": 1.5}])
def test_invalid_motion_is_refused(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        ClipMotion(**bad)


def _write_dawn_like(root: pathlib.Path) -> dict:
    """Write one 64x48 still per DAWN condition, each with one centred car in a Pascal VOC file; return the boxes."""
    boxes = {}
    for index, condition in enumerate(("Fog", "Rain", "Sand", "Snow")):
        voc_dir = root / condition / f"{condition}_PASCAL_VOC"
        voc_dir.mkdir(parents=True)
        name = f"{condition.lower()}-{index + 1}"
        image = np.full((48, 64, 3), 30 + 40 * index, np.uint8)
        image[16:32, 22:42] = 220
        cv2.imwrite(str(root / condition / f"{name}.png"), image)
        (voc_dir / f"{name}.xml").write_text(
            "<annotation><size><width>64</width><height>48</height></size><object><name>car</name>"
            "<bndbox><xmin>22</xmin><ymin>16</ymin><xmax>42</xmax><ymax>32</ymax></bndbox></object></annotation>")
        boxes[name] = [22, 16, 42, 32]
    return boxes


def test_make_bag_turns_each_still_into_a_clip(tmp_path, capsys):
    boxes = _write_dawn_like(tmp_path / "dawn")
    bag = tmp_path / "bag"
    assert make_bag([str(tmp_path / "dawn"), str(bag), "--per-condition", "1", "--clip-seconds", "0.3",
                     "--rate", "10"]) == 0
    manifest = json.loads((bag / "cadenet_manifest.json").read_text())
    assert manifest["names"] == [f"{name}#{k:03d}" for name in boxes for k in range(3)]
    assert manifest["clip"]["frames_per_clip"] == 3 and manifest["clip"]["seed"] == 0
    assert manifest["clip"]["zoom"] == ClipMotion().zoom and manifest["frames"] == 12
    with BagReader(bag) as reader:
        assert reader.topics["/camera/image_raw"] == ("sensor_msgs/msg/Image", 12)
        assert reader.topics["/dawn/ground_truth"][1] == 12 and reader.topics["/dawn/weather"][1] == 12
        truths = [m for _, _, m in reader.decoded(["/dawn/ground_truth"])]
        stamps = [t for _, t, _ in reader.decoded(["/camera/image_raw"])]
        labels = [m.condition for _, _, m in reader.decoded(["/dawn/weather"])]
    assert np.allclose(np.diff(stamps), 100_000_000)
    assert labels == [c for c in ("fog", "rain", "sand", "snow") for _ in range(3)]
    first, last = truths[0].detections[0], truths[2].detections[0]
    # The first frame is the whole still: the box as annotated; by the last the zoom has grown it.
    assert [first.x_min, first.y_min, first.x_max, first.y_max] == pytest.approx(boxes["fog-1"], abs=1e-4)
    assert last.x_max - last.x_min == pytest.approx(20 * ClipMotion().zoom, rel=0.02)
    assert make_bag([str(tmp_path / "dawn"), str(tmp_path / "bad"), "--clip-seconds", "1", "--clip-zoom",
                     "0.5"]) == 2
    assert "zoom" in capsys.readouterr().err


def test_clips_refuse_a_video_and_leave_old_fingerprints_alone(tmp_path, capsys):
    video = tmp_path / "drive.mp4"
    video.write_bytes(b"not opened: refused before reading")
    assert make_bag([str(video), str(tmp_path / "bag"), "--clip-seconds", "1"]) == 2
    assert "--clip-seconds" in capsys.readouterr().err and not (tmp_path / "bag").exists()

    def fingerprint(*options) -> str:
        args: argparse.Namespace = build_parser().parse_args([str(tmp_path), str(tmp_path / "out"), *options])
        return _fingerprint(args)

    # Clip options count only with clips on; with them off the key is the one of bags made before clips.
    assert fingerprint() == fingerprint("--clip-zoom", "2", "--seed", "3")
    assert fingerprint("--clip-seconds", "1") != fingerprint()
    assert fingerprint("--clip-seconds", "1") != fingerprint("--clip-seconds", "1", "--seed", "1")
