"""
export_detector (`make models`): the shipped YOLO11n at other input shapes, int8, checked against the original.

    export_detector                                   # ../shared/models' YOLO11n -> data/models, DAWN's even half
    export_detector --shapes 640x384,1280x736 --source PATH --dawn PATH --out data/models

The only detector weights on the offline machines are Ultralytics' int8 OpenVINO export of YOLO11n, static at
640 x 640: a 16:9 frame letterboxed into it is 44 % grey padding. This tool reads that IR's weights back
into PyTorch (``ultralytics.nn.tasks.DetectionModel("yolo11n.yaml")``, fused: every convolution's int8 weights
times their per-channel scale, and its bias, matched to the fused model's state_dict by module name), then for
every ``--shapes`` entry (width x height, multiples of 32) traces it at that input, converts it to OpenVINO and
quantises it to int8 with ``nncf`` (Ultralytics' recipe: mixed preset, the detection head's decoding kept in
float), calibrated on images of DAWN's even half only (``--calibration-images`` of them, spread over the
conditions; the odd half is never seen). Each model goes to ``<out>/yolo11n_<W>x<H>_int8_openvino_model/``
with an Ultralytics ``metadata.yaml``, where ``cadenet_common.model_files`` finds it by name (``yolo11n_640x384``).

It checks itself, on ``--check-frames`` even-half frames, through the project's own detector path (letterbox
to the model's shape, decode, NMS, boxes mapped back): the PyTorch read-back at 640 x 640 against the shipped
IR (the weights came back), every exported model against the PyTorch model at its own shape (the int8
quantisation), and models that see the frame at the shipped model's scale (640 px on the longer side) against
the shipped IR itself. Agreement is the share of each side's boxes (conf >= 0.25) the other finds (same
class, IoU >= 0.7, conf >= 0.1), and the mean score difference of those pairs; below ``--min-agreement`` or
above ``--max-score-difference`` it fails, naming the model, and removes what it wrote. A rerun with the same
source, shapes and calibration skips the export in seconds. Writes ``<out>/export.json``.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import pathlib
import shutil
import sys
import time

import numpy as np
from tqdm import tqdm

from cadenet_common.detections import iou_matrix
from cadenet_common.detector import decode_yolo, Detector, Letterbox, PAD_VALUE
from cadenet_common.model_files import model_names, openvino_xml
from cadenet_common.shared_data import repository_data_dir, shared_dir
from cadenet_datasets.dawn import default_dawn_root, iter_samples, load_image, split_samples

DEFAULT_SHAPES = ("640x384", "640x448", "640x512", "960x544", "1280x736")
CHECK_CONFIDENCE = 0.1     # the detectors of the check report down to this score ...
CHECK_SCORE = 0.25         # ... and each side's boxes from this score must be found by the other
CHECK_IOU = 0.7


class ExportCheckError(RuntimeError):
    """An exported model disagrees with the one it was made from."""


def parse_shape(text: str) -> tuple[int, int]:
    """Return (height, width) of ``WIDTHxHEIGHT``; both multiples of the network's stride, 32."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"shape {text!r} is not WIDTHxHEIGHT") from None
    if width <= 0 or height <= 0 or width % 32 or height % 32:
        raise argparse.ArgumentTypeError(f"shape {text!r}: width and height must be positive multiples of 32")
    return height, width


def model_name(stem: str, shape: tuple[int, int]) -> str:
    """Return the name the detector resolves, e.g. ``yolo11n_640x384`` (width x height)."""
    return f"{stem}_{shape[1]}x{shape[0]}"


def _constant(node) -> np.ndarray:
    """Return the value of an IR constant subgraph (Constant, Convert, Multiply, Subtract: the int8 decompression)."""
    kind = node.get_type_name()
    if kind == "Constant":
        return node.get_data().astype(np.float32)
    inputs = [_constant(node.input_value(i).get_node()) for i in range(node.get_input_size())]
    if kind == "Convert":
        return inputs[0]
    if kind == "Multiply":
        return inputs[0] * inputs[1]
    if kind == "Subtract":
        return inputs[0] - inputs[1]
    raise ValueError(f"unexpected {kind} in a weight subgraph ({node.get_friendly_name()})")


def read_ir_weights(xml: pathlib.Path) -> dict[str, np.ndarray]:
    """
    Return every convolution's weight and bias of an Ultralytics OpenVINO export, keyed as the fused model's state.

    The IR's ops are named after the PyTorch modules they were traced from (``__module.model.2.cv1.conv/...``);
    the weight of each (Group)Convolution is its int8 constant times its per-channel scale (dequantised), its
    bias the constant of the Add that follows it (the batch norm folded in).
    """
    import openvino

    model = openvino.Core().read_model(str(xml))
    weights = {}
    for op in model.get_ordered_ops():
        if op.get_type_name() not in ("Convolution", "GroupConvolution"):
            continue
        module = op.get_friendly_name().split("/", 1)[0].removeprefix("__module.")
        weight = _constant(op.input_value(1).get_node())
        if op.get_type_name() == "GroupConvolution":  # (groups, out / groups, in / groups, k, k) -> torch's
            weight = weight.reshape(-1, *weight.shape[2:])
        weights[f"{module}.weight"] = weight
        for target in op.output(0).get_target_inputs():
            follower = target.get_node()
            if follower.get_type_name() == "Add":
                weights[f"{module}.bias"] = _constant(follower.input_value(1).get_node()).reshape(-1)
    return weights


def torch_model_from_ir(source: pathlib.Path, architecture: str = "yolo11n.yaml"):
    """Return the fused PyTorch DetectionModel holding the IR's weights (any input size), with its class names."""
    import torch
    from ultralytics.nn.tasks import DetectionModel

    xml = openvino_xml(source)
    if xml is None:
        raise FileNotFoundError(f"no OpenVINO IR (.xml) at {source}")
    detector_names = model_names(xml)
    model = DetectionModel(architecture, nc=len(detector_names), verbose=False).eval().fuse(verbose=False)
    weights = read_ir_weights(xml)
    state = model.state_dict()
    missing, unused = sorted(set(state) - set(weights)), sorted(set(weights) - set(state))
    if missing or unused:
        raise ValueError(f"{xml}: the IR's constants do not match {architecture}'s fused state "
                         f"(missing {missing[:5]}, unused {unused[:5]})")
    loaded = {}
    for key, value in state.items():
        if weights[key].size != value.numel():
            raise ValueError(f"{xml}: {key} holds {weights[key].shape}, the model wants {tuple(value.shape)}")
        loaded[key] = torch.from_numpy(weights[key]).reshape(value.shape)
    model.load_state_dict(loaded)
    model.names = dict(enumerate(detector_names))
    for parameter in model.parameters():
        parameter.requires_grad = False
    return model


class TorchDetector:
    """The PyTorch model through the project's own letterbox, decode and NMS, at a fixed input shape."""

    def __init__(self, model, shape: tuple[int, int], confidence: float = CHECK_CONFIDENCE, iou: float = 0.45):
        self.model, self.input_shape, self.confidence, self.iou = model, shape, confidence, iou
        self.source = f"PyTorch read-back at {shape[1]}x{shape[0]}"

    def detect(self, bgr: np.ndarray):
        import torch

        from cadenet_common.detections import Detections

        letterbox = Letterbox(*bgr.shape[:2], *self.input_shape)
        canvas = letterbox.apply(bgr, np.full((*self.input_shape, 3), PAD_VALUE, np.uint8))
        tensor = torch.from_numpy(np.ascontiguousarray(canvas[:, :, ::-1].transpose(2, 0, 1)))[None].float() / 255
        with torch.no_grad():
            output = self.model(tensor)
        output = (output[0] if isinstance(output, (tuple, list)) else output)[0].numpy()
        boxes, scores, class_ids = decode_yolo(output, self.confidence, self.iou)
        return Detections(letterbox.to_frame(boxes), scores, class_ids)


def agreement(reference: list, candidate: list) -> dict:
    """Return how well two detectors' outputs on the same frames agree (module doc)."""
    found, wanted, pairs = [0, 0], [0, 0], []
    for ref, cand in zip(reference, candidate):
        for side, (a, b) in enumerate(((ref, cand), (cand, ref))):
            strong = np.flatnonzero(a.scores >= CHECK_SCORE)
            wanted[side] += len(strong)
            if not len(strong) or not len(b):
                continue
            overlap = iou_matrix(a.boxes[strong], b.boxes)
            overlap[a.class_ids[strong][:, None] != b.class_ids[None, :]] = 0.0
            best = overlap.argmax(1)
            hit = overlap[np.arange(len(strong)), best] >= CHECK_IOU
            found[side] += int(hit.sum())
            if side == 0:
                pairs.extend(np.abs(a.scores[strong][hit] - b.scores[best[hit]]).tolist())
    return {"reference_found": found[0] / max(wanted[0], 1), "candidate_found": found[1] / max(wanted[1], 1),
            "reference_boxes": wanted[0], "candidate_boxes": wanted[1],
            "mean_score_difference": float(np.mean(pairs)) if pairs else 0.0, "matched_pairs": len(pairs)}


def check(name: str, reference, candidate, frames: list, minimum: float, max_score_difference: float) -> dict:
    """Compare two detectors on ``frames``; raise :class:`ExportCheckError` naming ``name`` when they disagree."""
    result = agreement([reference.detect(f) for f in frames], [candidate.detect(f) for f in frames])
    result.update(reference=str(reference.source), candidate=str(candidate.source))
    line = (f"{name}: {result['reference_found']:.3f} of the reference's {result['reference_boxes']} boxes found, "
            f"{result['candidate_found']:.3f} of its own {result['candidate_boxes']} confirmed, mean score "
            f"difference {result['mean_score_difference']:.3f} (against {result['reference']})")
    print(f"export_detector: check {line}", flush=True)
    if (min(result["reference_found"], result["candidate_found"]) < minimum
            or result["mean_score_difference"] > max_score_difference or result["reference_boxes"] == 0):
        raise ExportCheckError(f"{line}: below the agreement of {minimum} or above the score difference of "
                               f"{max_score_difference}")
    result["passed"] = True
    return result


def spread(samples: list, count: int, offset: int = 0) -> list:
    """Return ``count`` samples evenly spread over ``samples`` (all conditions alike), starting at ``offset``."""
    if count >= len(samples):
        return list(samples)
    step = len(samples) / count
    return [samples[(int(i * step) + offset) % len(samples)] for i in range(count)]


def file_hash(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def export_shape(model, shape: tuple[int, int], calibration: list, out_dir: pathlib.Path, metadata: dict) -> None:
    """Trace ``model`` at ``shape``, convert to OpenVINO, quantise to int8 with nncf on ``calibration``, save."""
    import logging

    import nncf
    import openvino
    import torch
    from ultralytics.nn.modules import Detect
    from ultralytics.utils.export.openvino import torch2openvino
    import yaml

    for module in model.modules():
        if isinstance(module, Detect):  # as Ultralytics' exporter: one decoded (4 + C, N) output
            module.dynamic, module.export, module.format, module.shape = False, True, "openvino", None
    height, width = shape
    example = torch.zeros(1, 3, height, width)
    model(example)

    def transform(bgr):
        canvas = Letterbox(*bgr.shape[:2], height, width).apply(bgr, np.full((height, width, 3), PAD_VALUE,
                                                                             np.uint8))
        return (canvas[:, :, ::-1].transpose(2, 0, 1)[None] / np.float32(255)).astype(np.float32)

    nncf.set_log_level(logging.WARNING)  # its per-operation lines would bury the progress
    dataset = nncf.Dataset(calibration, transform)
    ov_model = torch2openvino(model, example, quantize=8, calibration_dataset=dataset, int8_detect=True)
    ov_model.set_rt_info("YOLO", ["model_info", "model_type"])
    ov_model.set_rt_info(True, ["model_info", "reverse_input_channels"])
    ov_model.set_rt_info(PAD_VALUE, ["model_info", "pad_value"])
    ov_model.set_rt_info([255.0], ["model_info", "scale_values"])
    ov_model.set_rt_info("fit_to_window_letterbox", ["model_info", "resize_type"])
    out_dir.mkdir(parents=True, exist_ok=True)
    openvino.save_model(ov_model, str(out_dir / "yolo11n.xml"), compress_to_fp16=False)
    (out_dir / "metadata.yaml").write_text(yaml.safe_dump({**metadata, "imgsz": [height, width]}, sort_keys=False))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="export_detector", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--source", type=pathlib.Path, default=shared_dir() / "models" / "yolo11n_int8_openvino_model",
                        help="the shipped int8 OpenVINO export (default ../shared/models/yolo11n_int8_openvino_model)")
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default ../shared/dawn)")
    parser.add_argument("--out", type=pathlib.Path, default=(repository_data_dir() or pathlib.Path("data")) / "models")
    parser.add_argument("--shapes", type=lambda t: [parse_shape(s) for s in t.split(",") if s],
                        default=[parse_shape(s) for s in DEFAULT_SHAPES],
                        help=f"input shapes WIDTHxHEIGHT, comma-separated (default {','.join(DEFAULT_SHAPES)})")
    parser.add_argument("--calibration-images", type=int, default=96,
                        help="DAWN even-half images nncf calibrates on (96)")
    parser.add_argument("--check-frames", type=int, default=12, help="even-half frames of the self-check (12)")
    parser.add_argument("--min-agreement", type=float, default=0.85)
    parser.add_argument("--max-score-difference", type=float, default=0.08)
    parser.add_argument("--force", action="store_true", help="export again even where a checked model exists")
    args = parser.parse_args(argv)
    xml = openvino_xml(args.source)
    if xml is None:
        print(f"export_detector: no OpenVINO IR at {args.source}: the shipped YOLO11n int8 export is read from "
              f"../shared/models (or pass --source PATH)", file=sys.stderr)
        return 2
    dawn = args.dawn or default_dawn_root()
    even = split_samples(iter_samples(dawn), "even") if pathlib.Path(dawn).is_dir() else []
    if not even:
        print(f"export_detector: no DAWN images at {dawn}: the int8 calibration needs its even half "
              f"(pass --dawn PATH)", file=sys.stderr)
        return 2
    calibration_samples = spread(even, args.calibration_images)
    check_samples = spread(even, args.check_frames, offset=1)  # not calibration images
    key_base = {"source_bin": file_hash(xml.with_suffix(".bin")), "calibration": hashlib.sha256(
        "\n".join(s.image_path.name for s in calibration_samples).encode()).hexdigest()[:16]}
    report_path = args.out / "export.json"
    previous = json.loads(report_path.read_text()) if report_path.is_file() else {}
    report = {"source": str(args.source), "dawn_split": "even", "calibration_images": len(calibration_samples),
              "check_frames": len(check_samples), "models": dict(previous.get("models", {}))}
    names = [model_name("yolo11n", shape) for shape in args.shapes]
    todo = []
    for name, shape in zip(names, args.shapes):
        key = {**key_base, "shape": list(shape)}
        folder = args.out / f"{name}_int8_openvino_model"
        done = report["models"].get(name, {})
        if not args.force and done.get("key") == key and done.get("passed") and openvino_xml(folder) is not None:
            print(f"export_detector: {name} is current ({folder}), skipped")
        else:
            todo.append((name, shape, key, folder))
    if not todo:
        return 0

    import yaml

    start = time.perf_counter()
    frames = [load_image(s.image_path) for s in check_samples]
    model = torch_model_from_ir(args.source)
    shipped = Detector(str(args.source), confidence=CHECK_CONFIDENCE)
    try:
        report["read_back"] = check("PyTorch read-back 640x640", shipped, TorchDetector(model, (640, 640)), frames,
                                    args.min_agreement, args.max_score_difference)
    except ExportCheckError as error:
        print(f"export_detector: FAILED: {error}", file=sys.stderr)
        return 1
    metadata = yaml.safe_load((xml.parent / "metadata.yaml").read_text()) if (xml.parent / "metadata.yaml").is_file() \
        else {"task": "detect", "stride": 32, "batch": 1, "names": model.names}
    metadata["description"] = (f"{metadata.get('description', 'YOLO11n')}; weights read back from {xml.name} "
                               f"({key_base['source_bin']}) and re-quantised by nncf on DAWN's even half "
                               f"(cadenet export_detector)")
    calibration = [load_image(s.image_path) for s in tqdm(calibration_samples, desc="calibration images",
                                                          unit="image")]
    for name, shape, key, folder in tqdm(todo, desc="export", unit="model"):
        shutil.rmtree(folder, ignore_errors=True)
        began = time.perf_counter()
        export_shape(torch_model_from_ir(args.source), shape, calibration, folder, metadata)
        entry = {"key": key, "folder": str(folder), "input_shape": list(shape), "seconds": 0.0, "checks": {}}
        try:
            exported = Detector(str(folder), confidence=CHECK_CONFIDENCE)
            if tuple(exported.input_shape) != tuple(shape):
                raise ExportCheckError(f"{name}: the IR reports {exported.input_shape}, not {shape}")
            entry["checks"]["int8_vs_pytorch"] = check(f"{name} int8 against PyTorch at its shape",
                                                       TorchDetector(model, shape), exported, frames,
                                                       args.min_agreement, args.max_score_difference)
            if max(shape) == 640:  # sees the frame at the shipped model's scale: compare with it directly
                entry["checks"]["vs_shipped"] = check(f"{name} against the shipped 640x640 IR", shipped, exported,
                                                      frames, args.min_agreement, args.max_score_difference)
        except ExportCheckError as error:
            shutil.rmtree(folder, ignore_errors=True)
            report["models"].pop(name, None)
            args.out.mkdir(parents=True, exist_ok=True)
            report_path.write_text(json.dumps(report, indent=1))
            print(f"export_detector: FAILED, {name} removed: {error}", file=sys.stderr)
            return 1
        entry.update(passed=True, seconds=round(time.perf_counter() - began, 1))
        report["models"][name] = entry
        report_path.write_text(json.dumps(report, indent=1))
        print(f"export_detector: {name} -> {folder} ({entry['seconds']:.0f} s)", flush=True)
    print(f"export_detector: {len(todo)} model(s) exported and checked in {time.perf_counter() - start:.0f} s; "
          f"{report_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
