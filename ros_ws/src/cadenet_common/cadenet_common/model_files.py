"""
Where a detector's weights come from, and how they are loaded without running code from them.

Weights resolve in this order (first hit wins):
  1. the ``model`` argument as a path (an OpenVINO IR folder, a ``.pt``, ``.onnx``, ...);
  2. a file or folder of that name (also ``<name>.pt``, ``<name>_openvino_model``,
     ``<name>_int8_openvino_model``) in ``$CADENET_MODEL_DIR``, then ``$CADENET_SHARED/models``,
     then ``../shared/models`` beside the repository;
  3. the standard Ultralytics download of ``<name>.pt`` (needs the internet).
If none works, :class:`ModelNotFoundError` says where the weights were looked for and where
to put them. The models ``make models`` derives from the shipped weights (the same YOLO11n at other input
shapes, ``cadenet_evaluation.export_detector``) are found in ``data/models`` of the repository, searched
after ``$CADENET_MODEL_DIR``.

No code runs from a model file. OpenVINO IR, ONNX and TensorRT files hold no Python objects; a
``.pt`` checkpoint is a pickle, which could run anything when unpickled, so it is loaded only
through Ultralytics' restricted loader (``torch.load(weights_only=True)`` against an allow-list
of its own model classes); a checkpoint that references anything else is refused with
:class:`UnsafeModelError`, which names the safe formats.
"""
from __future__ import annotations

import os
import pathlib
import time

from cadenet_common.detections import COCO_NAMES
from cadenet_common.shared_data import repository_data_dir, repository_shared_dir


DEFAULT_MODEL = "yolo11n"
# The shipped YOLO11n at the frames' own aspects (``make models``: 16:9, 16:10, 5:4, then the shipped 640x640 for the
# rest), as a family: each frame or tile goes to the member of its aspect; without them, the shipped model.
SHAPED_YOLO11N = "yolo11n_640x384,yolo11n_640x448,yolo11n_640x512,yolo11n"
_SUFFIXES = ("", ".pt", "_openvino_model", "_int8_openvino_model", ".onnx")


class ModelNotFoundError(FileNotFoundError):
    """No weights for the requested model; the message says where to put them."""


class UnsafeModelError(ValueError):
    """A model file that could run code when loaded (a pickle referencing unknown objects); refused."""


SAFE_FORMATS = ("an OpenVINO export folder (yolo export format=openvino)", "ONNX (.onnx)",
                "a TensorRT engine (.engine)", "an official Ultralytics .pt checkpoint (loaded weights-only)")


def _restricted_yolo(path: str, task: str = "detect"):
    """Return ``ultralytics.YOLO(path)`` with pickled checkpoints loaded weights-only (no code runs)."""
    import ultralytics.nn.tasks as tasks  # heavy import, kept out of module import time
    from ultralytics import YOLO

    tasks.SAFE_LOAD = True  # the process-wide switch of Ultralytics' restricted loader (ULTRALYTICS_SAFE_LOAD)
    try:
        return YOLO(path, task=task)
    except TypeError as error:
        if "outside the supported" in str(error) or "weights_only" in str(error):
            raise UnsafeModelError(
                f"refused to load {path}: it is a pickle that references objects outside the allow-list of "
                f"Ultralytics model classes, and unpickling it could run code. Use one of: "
                f"{'; '.join(SAFE_FORMATS)}.") from None
        raise


def model_search_dirs() -> list[pathlib.Path]:
    dirs = []
    if os.environ.get("CADENET_MODEL_DIR"):
        dirs.append(pathlib.Path(os.environ["CADENET_MODEL_DIR"]))
    data = repository_data_dir()
    if data is not None:
        dirs.append(data / "models")  # what `make models` writes
    if os.environ.get("CADENET_SHARED"):
        dirs.append(pathlib.Path(os.environ["CADENET_SHARED"]) / "models")
    shared = repository_shared_dir()
    if shared is not None:
        dirs.append(shared / "models")
    unique = []
    for d in dirs:
        if d not in unique:
            unique.append(d)
    return unique


def resolve_local_model(model: str) -> pathlib.Path | None:
    """Return the local weights for ``model`` (path or name), or None."""
    path = pathlib.Path(os.path.expanduser(model))
    if path.exists():
        return path
    stem = path.name
    for suffix in (".pt", ".onnx"):
        if stem.endswith(suffix):
            stem = stem[: -len(suffix)]
    for directory in model_search_dirs():
        for suffix in _SUFFIXES:
            candidate = directory / f"{stem}{suffix}"
            if candidate.exists():
                return candidate
    return None


def is_path(model: str) -> bool:
    """Return whether ``model`` names a file or folder (a path, or a weights file's name) rather than a model."""
    return os.sep in model or model.endswith((".pt", ".onnx", ".engine", ".xml"))


def choose_model(model: str, fallback: str = "") -> tuple[str, str]:
    """
    Return the model to load and, when it is ``fallback``, why: ``model`` has no local weights.

    A path (:func:`is_path`) is never replaced: it is loaded or refused with its own error.

    ``model`` may be a comma-separated family of input shapes (:class:`Detector`): the members that exist are
    kept, with ``fallback`` for the frames the missing ones would have taken.

    For a model made by ``make models`` (``yolo11n_640x384``) with the shipped one as the fallback: a fresh
    clone without the generated models still runs, and says so. Without a fallback ``model`` is returned
    as it is (its standard download may still provide it).
    """
    names = [m.strip() for m in model.split(",") if m.strip()]
    found = [m for m in names if resolve_local_model(m) is not None]
    asked_for = [m for m in names if m not in found and is_path(m)]
    if not fallback or found == names or asked_for:  # a file asked for is loaded or refused, never replaced
        return model, ""
    tried = ", ".join(str(d) for d in model_search_dirs()) or "(no model dirs)"
    missing = [m for m in names if m not in found]
    if found and len(names) > 1:  # a family of shapes: the ones there are, the fallback for the other frames
        kept = ",".join(found + ([fallback] if fallback not in found else []))
        return kept, f"no weights for {missing} in {tried} (`make models` derives them): using {kept!r}"
    return fallback, (f"no weights for {model!r} in {tried} (`make models` derives it from the shipped "
                      f"YOLO11n): using {fallback!r}")


# A failed download is not tried again for this long (a marker file in $CADENET_CACHE_DIR, default ~/.cache/cadenet):
# offline, each attempt took 2 to 5 s of every restart of a node that falls back (the quality stream's restart budget
# is 15 s), and a car without a network would retry on every restart.
DOWNLOAD_RETRY_S = 300.0


def _download_marker(standard: str) -> pathlib.Path:
    root = pathlib.Path(os.environ.get("CADENET_CACHE_DIR") or pathlib.Path.home() / ".cache" / "cadenet")
    return root / "failed_downloads" / standard


def _download_failed_ago(standard: str) -> float | None:
    """Return how many s ago the download of ``standard`` failed, if less than DOWNLOAD_RETRY_S ago."""
    try:
        ago = time.time() - _download_marker(standard).stat().st_mtime
    except OSError:
        return None
    return ago if 0.0 <= ago < DOWNLOAD_RETRY_S else None


def _note_download_failed(standard: str) -> None:
    marker = _download_marker(standard)
    try:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
    except OSError:  # a read-only home: every start tries again, as before
        pass


def load_yolo(model: str = DEFAULT_MODEL, allow_download: bool = True):
    """Return an ``ultralytics.YOLO`` for a path or name, resolving local weights first."""
    local = resolve_local_model(model)
    if local is not None:
        return _restricted_yolo(str(local)), str(local)
    tried = [str(d) for d in model_search_dirs()]
    name = pathlib.Path(model).name
    download_error = ""
    if allow_download and os.sep not in model:
        standard = name if name.endswith(".pt") else f"{name}.pt"
        failed_ago = _download_failed_ago(standard)
        if failed_ago is not None:
            download_error = (f"; the standard download of {standard!r} failed {failed_ago:.0f} s ago, not tried again "
                              f"before {DOWNLOAD_RETRY_S:.0f} s")
        else:
            try:
                return _restricted_yolo(standard), standard
            except UnsafeModelError:
                raise
            except Exception as error:  # no internet, unknown name, ...
                _note_download_failed(standard)
                download_error = f"; the standard download of {standard!r} failed: {error}"
    raise ModelNotFoundError(
        f"no weights for model {model!r}: not a path, not in {tried or ['(no model dirs)']}"
        f"{download_error}. Put the weights (a .pt file or an OpenVINO export folder) into "
        f"$CADENET_MODEL_DIR or ../shared/models, or pass the full path as the model parameter.")


def openvino_xml(path: str | os.PathLike) -> pathlib.Path | None:
    """Return the IR's .xml for an OpenVINO export folder or .xml file, else None."""
    path = pathlib.Path(path)
    if path.is_file():
        return path if path.suffix == ".xml" else None
    if path.is_dir():
        return next(iter(sorted(path.glob("*.xml"))), None)
    return None


def model_names(xml: pathlib.Path) -> tuple:
    """Return the class names of an Ultralytics export (its metadata.yaml), COCO's without one."""
    metadata = xml.parent / "metadata.yaml"
    if metadata.is_file():
        import yaml

        names = (yaml.safe_load(metadata.read_text()) or {}).get("names") or {}
        if names:
            return tuple(str(names[i]) for i in sorted(names))
    return COCO_NAMES
