"""Calibration files: what a calibration holds, written and read back, and the model to use.

:class:`CameraCalibration` is what a calibration file holds; :func:`write_calibration` writes it
as OpenCV FileStorage YAML and (optionally) ROS ``camera_info`` YAML, :func:`read_calibration`
reads both back losslessly, and :func:`load_camera_model` picks the ground-truth or calibrated
model for the vision pipeline.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync import paths as _paths
from visionsync.atomic import atomic_write
from visionsync.errors import CalibrationError, ConfigError
from visionsync.geometry.camera import CameraModel
from visionsync.inputs import read_bytes

__all__ = [
    "CameraCalibration",
    "Format",
    "write_calibration",
    "calibration_writers",
    "read_calibration",
    "check_calibration_file",
    "load_camera_model",
    "pinhole_model",
    "default_calibration_name",
    "calibration_paths",
    "lens_mismatch",
    "CALIBRATION_DIR",
]

log = logging.getLogger(__name__)

#: Where calibration files are kept (``calibration/`` at the repository root).
CALIBRATION_DIR = _paths.CALIBRATION_DIR  # where calibrations are written (see visionsync.paths)


@dataclass(frozen=True)
class CameraCalibration:
    """Contents of a calibration file.

    Attributes:
        camera: the calibrated model (intrinsics, distortion and, when known, pose).
        has_pose: whether the file holds the camera's pose (ROS ``camera_info`` does not).
        meta: how it was produced (scene, board, views, date, RMS ...), plain values.
    """

    camera: CameraModel
    has_pose: bool = True
    meta: dict[str, object] = field(default_factory=dict)


#: File layouts: OpenCV FileStorage YAML, ROS ``camera_info`` YAML, or both.
Format = Literal["opencv", "ros", "both"]


def _ros_path(path: Path) -> Path:
    return path.with_name(path.stem + ".ros.yaml")


def calibration_paths(path: Path, fmt: Format = "both") -> list[Path]:
    """The files :func:`write_calibration` writes for ``path`` in layout ``fmt``."""
    path = Path(path)
    if fmt == "both":
        return [path, _ros_path(path)]
    return [path]  # "opencv", or "ros" at the path itself


def calibration_writers(
    calibration: CameraCalibration, fmt: Format = "both"
) -> list[Callable[[Path], None]]:
    """One function per file of layout ``fmt`` (the order of :func:`calibration_paths`), each
    writing its file to the path it is given (a temporary: the format is given, not inferred from
    the name)."""
    if fmt not in ("opencv", "ros", "both"):
        raise ConfigError(f"unknown calibration format {fmt!r}; valid: opencv, ros, both")
    cam = calibration.camera

    def opencv(tmp: Path) -> None:
        # Written to memory, then by Python: a write that fails (a full disk) raises, where
        # OpenCV's own file writing would report nothing.
        flags = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | cv2.FILE_STORAGE_FORMAT_YAML
        fs = cv2.FileStorage(".yaml", flags)
        try:
            fs.write("camera_name", cam.name)
            fs.write("image_width", int(cam.width))
            fs.write("image_height", int(cam.height))
            fs.write("camera_matrix", np.asarray(cam.K, dtype=np.float64))
            fs.write("distortion_model", "plumb_bob")
            fs.write("distortion_coefficients", np.asarray(cam.dist, dtype=np.float64).reshape(1, 5))
            if calibration.has_pose:
                fs.write("R_world_cam", np.asarray(cam.R_world_cam, dtype=np.float64))
                fs.write("p_world_cam", np.asarray(cam.p_world_cam, dtype=np.float64).reshape(3, 1))
            fs.startWriteStruct("meta", cv2.FileNode_MAP)
            for key, value in calibration.meta.items():
                _write_value(fs, key, value)
            fs.endWriteStruct()
            text = fs.releaseAndGetString()
        finally:
            fs.release()
        tmp.write_text(text, encoding="utf-8")

    def ros(tmp: Path) -> None:
        tmp.write_text(_ros_text(cam), encoding="utf-8")

    writers: list[Callable[[Path], None]] = [opencv] if fmt in ("opencv", "both") else []
    return writers + ([ros] if fmt in ("ros", "both") else [])


def write_calibration(
    calibration: CameraCalibration, path: Path, fmt: Format = "both"
) -> list[Path]:
    """Write ``calibration`` to ``path`` (OpenCV FileStorage YAML) and/or ``<stem>.ros.yaml``.

    Each file is written atomically (a temporary file renamed), replacing one that exists (the
    command line checks its outputs first and publishes them as one unit: ``visionsync
    calibrate``). Doubles are written with 17 significant digits, so :func:`read_calibration`
    returns exactly the same numbers.

    Returns:
        The paths written.
    """
    writers = calibration_writers(calibration, fmt)
    return [atomic_write(p, w) for p, w in zip(calibration_paths(Path(path), fmt), writers, strict=True)]


def _write_value(fs: cv2.FileStorage, key: str, value: object) -> None:
    if isinstance(value, dict):
        fs.startWriteStruct(key, cv2.FileNode_MAP)
        for k, v in value.items():
            _write_value(fs, str(k), v)
        fs.endWriteStruct()
    elif isinstance(value, bool):
        fs.write(key, int(value))
    elif isinstance(value, (int, float, str)):
        fs.write(key, value)
    elif isinstance(value, (list, tuple, np.ndarray)):
        arr = np.asarray(value, dtype=np.float64)
        fs.write(key, arr.reshape(1, -1) if arr.ndim <= 1 else arr)
    else:
        kind = type(value).__name__
        raise ConfigError(f"calibration metadata {key!r} has unsupported type {kind}")


def _fmt(values: ArrayLike) -> str:
    return ", ".join(repr(float(v)) for v in np.asarray(values, dtype=float).reshape(-1))


def _ros_text(cam: CameraModel) -> str:
    P = np.hstack([cam.K, np.zeros((3, 1))])
    return (
        f"image_width: {cam.width}\n"
        f"image_height: {cam.height}\n"
        f"camera_name: {cam.name}\n"
        f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: [{_fmt(cam.K)}]\n"
        "distortion_model: plumb_bob\n"
        f"distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [{_fmt(cam.dist)}]\n"
        f"rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [{_fmt(np.eye(3))}]\n"
        f"projection_matrix:\n  rows: 3\n  cols: 4\n  data: [{_fmt(P)}]\n"
    )


def _read_matrix(
    fs: cv2.FileStorage, key: str, shape: tuple[int, int], path: Path
) -> NDArray[np.float64]:
    """Matrix ``key`` of shape ``shape`` (a vector may be stored as a row or a column), read
    entry by entry, so that a header that disagrees with its data is a message, not an OpenCV
    assertion; every entry must be a finite number."""
    where = f"calibration file {str(path)!r}: {key}"
    node = fs.getNode(key)
    if node.empty():
        raise CalibrationError(f"calibration file {str(path)!r} lacks {key!r}")
    if not node.isMap():
        raise CalibrationError(f"{where} is not a matrix (a table with rows, cols and data)")
    data = node.getNode("data")
    if data.empty() or not data.isSeq():
        raise CalibrationError(f"{where} has no data list")
    values = []
    for i in range(data.size()):
        v = data.at(i)
        if not (v.isReal() or v.isInt()):
            raise CalibrationError(f"{where}: entry {i + 1} of its data is not a number")
        values.append(v.real())
    n = shape[0] * shape[1]
    rows, cols = node.getNode("rows"), node.getNode("cols")
    if not (rows.empty() and cols.empty()):
        if not (rows.isInt() and cols.isInt()):
            raise CalibrationError(f"{where}: rows and cols must be integers")
        r, c = int(rows.real()), int(cols.real())
        if r * c != len(values):
            raise CalibrationError(f"{where} says {r}x{c} ({r * c} values) but its data holds "
                                   f"{len(values)}; the header and the data disagree")
        vector = 1 in shape and 1 in (r, c)
        if (r, c) != shape and not (vector and r * c == n):
            raise CalibrationError(f"{where} is {r}x{c}; expected {shape[0]}x{shape[1]}")
    if len(values) != n:
        raise CalibrationError(f"{where} has {len(values)} values; expected {shape[0]}x{shape[1]}")
    arr = np.array(values, dtype=np.float64).reshape(shape)
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i, j = divmod(int(bad[0]), shape[1])
        raise CalibrationError(f"{where} holds a non-finite value ({float(arr.flat[bad[0]])} at row {i + 1}, "
                               f"column {j + 1}); every entry must be a finite number")
    return arr


def _check_intrinsics(K: NDArray[np.float64], width: int, height: int, path: Path) -> None:
    """A pinhole camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]]: focal lengths > 0, the
    principal point inside the image; each fault its own message."""
    where = f"calibration file {str(path)!r}: camera_matrix"
    if width <= 0 or height <= 0:
        raise CalibrationError(f"calibration file {str(path)!r}: image_width and image_height must "
                               f"be > 0, got {width}x{height}")
    for name, v in (("fx (row 1, column 1)", K[0, 0]), ("fy (row 2, column 2)", K[1, 1])):
        if not v > 0:
            raise CalibrationError(f"{where} {name} = {v:g} must be > 0 (a focal length in pixels)")
    centre = (("cx (row 1, column 3)", K[0, 2], width), ("cy (row 2, column 3)", K[1, 2], height))
    for name, v, size in centre:
        if not 0.0 <= v <= size:
            raise CalibrationError(f"{where} {name} = {v:g} must lie in the image, 0..{size} px")
    if K[1, 0] != 0.0 or list(K[2]) != [0.0, 0.0, 1.0]:
        raise CalibrationError(f"{where} must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]; got rows "
                               f"{K[1].tolist()} and {K[2].tolist()}")


def _read_value(node: cv2.FileNode) -> object:
    if node.isMap():
        if not node.getNode("dt").empty():
            return np.asarray(node.mat(), dtype=float).reshape(-1).tolist()
        return {k: _read_value(node.getNode(k)) for k in node.keys()}
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    if node.isString():
        return node.string()
    if node.isSeq():
        return [_read_value(node.at(i)) for i in range(node.size())]
    return None


def read_calibration(path: Path | str) -> CameraCalibration:
    """Read a calibration file written by :func:`write_calibration` (either layout).

    Raises:
        CalibrationError: the file is missing, is not YAML OpenCV can parse, or lacks or
            malforms a field (the message names the file and the field).
    """
    path = Path(path)
    try:
        os.lstat(path)
    except FileNotFoundError:
        listed = sorted(p.name for p in CALIBRATION_DIR.glob("*.yaml"))
        raise CalibrationError(
            f"calibration file {str(path)!r} does not exist; files in {CALIBRATION_DIR}: "
            f"{', '.join(listed) or 'none'}"
        ) from None
    except OSError:
        pass  # a loop, a path too long ...: read_bytes names it
    data = read_bytes(path, "calibration file", CalibrationError)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CalibrationError(
            f"calibration file {str(path)!r} is not a YAML text file (byte 0x{exc.object[exc.start]:02x} "
            f"at offset {exc.start} is not UTF-8)") from None
    try:  # parsed from the text read: the file is opened once, as a regular file
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY
                             | cv2.FILE_STORAGE_FORMAT_YAML)
        ok = fs.isOpened()
    except (cv2.error, SystemError) as exc:  # OpenCV's parser raises SystemError from Python
        raise CalibrationError(f"calibration file {str(path)!r} is malformed: {_parse_error(exc)}"
                               ) from None
    if not ok:
        raise CalibrationError(f"calibration file {str(path)!r} cannot be parsed as YAML")
    try:
        name = fs.getNode("camera_name").string() or path.stem
        w_node, h_node = fs.getNode("image_width"), fs.getNode("image_height")
        if w_node.empty() or h_node.empty() or not (w_node.isInt() and h_node.isInt()):
            raise CalibrationError(
                f"calibration file {str(path)!r} lacks integer image_width / image_height"
            )
        width, height = int(w_node.real()), int(h_node.real())
        K = _read_matrix(fs, "camera_matrix", (3, 3), path)
        dist = _read_matrix(fs, "distortion_coefficients", (1, 5), path).reshape(5)
        model = fs.getNode("distortion_model")
        if not model.empty() and model.string() != "plumb_bob":
            raise CalibrationError(
                f"calibration file {str(path)!r}: distortion_model {model.string()!r} is not "
                "supported; valid: plumb_bob"
            )
        has_pose = not fs.getNode("R_world_cam").empty()
        if has_pose:
            R = _read_matrix(fs, "R_world_cam", (3, 3), path)
            p = _read_matrix(fs, "p_world_cam", (3, 1), path).reshape(3)
        else:
            R, p = np.eye(3), np.zeros(3)
        meta_node = fs.getNode("meta")
        meta = _read_value(meta_node) if not meta_node.empty() else {}
    finally:
        fs.release()
    _check_intrinsics(K, width, height, path)
    try:
        camera = CameraModel(name=name, width=width, height=height, K=K,
                             dist=dist, R_world_cam=R, p_world_cam=p)
    except ConfigError as exc:
        raise CalibrationError(f"calibration file {str(path)!r}: {exc}") from exc
    return CameraCalibration(camera=camera, has_pose=has_pose,
                             meta=meta if isinstance(meta, dict) else {})


_OPENCV_PARSE = re.compile(r"\(-?\d+:[^)]*\)\s*(\w+)?\s*in function '.*?\((\d+)\): (.*)'\s*$", re.S)


def _parse_error(exc: BaseException) -> str:
    """What OpenCV's YAML parser objects to, with the line: ``line 13: missing ':'``.

    OpenCV raises ``cv2.error`` inside the ``FileStorage`` constructor, which reaches Python as
    a ``SystemError`` ("returned a result with an exception set") with the ``cv2.error`` as its
    cause.
    """
    cause = exc.__cause__ or exc.__context__ or exc
    text = str(cause).strip()
    m = _OPENCV_PARSE.search(text)
    if m:
        why = m.group(3).strip()
        why = why[:1].lower() + why[1:]
        return f"line {m.group(2)}: {why} (a truncated or hand-edited file?)"
    last = text.splitlines()[-1] if text else type(cause).__name__
    return re.sub(r"^OpenCV\([^)]*\) \S+: error: ", "", last)


def _lens(values: ArrayLike) -> str:
    return "(" + ", ".join(f"{float(v):.4g}" for v in np.asarray(values, dtype=float).reshape(-1)) + ")"


def lens_mismatch(calibration: CameraCalibration, dist: ArrayLike) -> str | None:
    """Why ``calibration`` was not made from frames rendered through lens ``dist``, or None.

    A file written by ``visionsync calibrate`` records the lens its frames were rendered with
    (``meta.applied_distortion``); that is compared with ``dist`` exactly. A file that records
    none (a real camera's) gives None: nothing to compare.
    """
    frames = np.asarray(dist, dtype=float).reshape(5)
    applied = calibration.meta.get("applied_distortion")
    if not (isinstance(applied, (list, tuple)) and len(applied) == 5):
        return None
    made = np.asarray(applied, dtype=float)
    if np.allclose(made, frames, rtol=0.0, atol=1e-12):
        return None
    return f"it was made from frames through lens {_lens(made)}, these frames go through {_lens(frames)}"


def load_camera_model(
    source: str | Path,
    truth: CameraModel,
    calibration_dir: Path = CALIBRATION_DIR,
    scene: str | None = None,
) -> CameraModel:
    """The camera model the vision pipeline uses.

    Args:
        source: ``"truth"`` (MuJoCo's camera with the configured lens distortion), ``"pinhole"``
            (the same without the lens: :func:`pinhole_model`), ``"auto"``
            (the calibration file ``<scene>_<camera>.yaml`` when present, else truth),
            ``"calibration"`` (that file, which must exist) or the path of a calibration file.
        truth: the ground-truth model (name and image size are checked against the file).
        calibration_dir: where ``"auto"`` and ``"calibration"`` look.
        scene: scene name, for the default file name.

    Raises:
        CalibrationError: missing or malformed file, a file without the camera pose, or one whose
            image size or camera name does not match the camera.
    """
    src = str(source)
    if src == "truth":
        return truth
    if src == "pinhole":
        return pinhole_model(truth)
    name = default_calibration_name(scene or "scene", truth.name)
    default = _paths.calibration_file(name) if calibration_dir == CALIBRATION_DIR else calibration_dir / name
    if src == "auto":
        if not default.is_file():
            log.info("no calibration file %s; using the ground-truth camera model", default)
            return truth
        why = lens_mismatch(read_calibration(default), truth.dist)
        if why is not None:
            log.warning("camera %r: not using %s (%s); measuring with the ground-truth model",
                        truth.name, default, why)
            return truth
        path = default
    elif src == "calibration":
        path = default
    else:
        path = Path(src)
    return check_calibration_file(path, truth.name, (truth.width, truth.height)).camera


def check_calibration_file(path: Path | str, camera: str, size: tuple[int, int]) -> CameraCalibration:
    """Read ``path`` (:func:`read_calibration`) and check it fits camera ``camera`` rendering
    ``size`` = (width, height) [px] and holds its pose, as the vision pipeline needs (a sweep checks
    every case's files so before it runs).

    Raises:
        CalibrationError: missing or malformed file, a file without the camera pose, or one whose
            image size or camera name does not match the camera.
    """
    path = Path(path)
    calib = read_calibration(path)
    cam = calib.camera
    width, height = size
    if (cam.width, cam.height) != (width, height):
        raise CalibrationError(
            f"calibration file {str(path)!r} is for a {cam.width}x{cam.height} image but camera "
            f"{camera!r} renders {width}x{height}; recalibrate at that size"
        )
    if cam.name != camera:
        raise CalibrationError(
            f"calibration file {str(path)!r} is for camera {cam.name!r}, not {camera!r}"
        )
    if not calib.has_pose:
        raise CalibrationError(
            f"calibration file {str(path)!r} holds intrinsics only (ROS camera_info layout); the "
            "vision pipeline also needs the camera pose: use the OpenCV file"
        )
    return calib


def pinhole_model(truth: CameraModel) -> CameraModel:
    """The uncalibrated camera: ``truth``'s intrinsics and pose with no lens distortion (an
    ideal pinhole), as a pipeline that ignores its lens measures with."""
    return replace(truth, dist=np.zeros(5))


def default_calibration_name(scene: str, camera: str) -> str:
    """File name of a scene camera's calibration: ``<scene>_<camera>.yaml``."""
    return f"{Path(scene).stem}_{camera}.yaml"
