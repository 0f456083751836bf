"""One camera's marker pipeline: rectify with the camera model, detect, measure world positions.

The camera model is the pipeline's only parameter that describes the camera: the ground truth
(MuJoCo's camera with the lens distortion its frames are rendered through) or a calibration.
The frame is first rectified with that model (:class:`~visionsync.geometry.lens.Rectifier`),
so the detector sees straight marker edges; markers are then measured with the rectified
canvas's ideal pinhole. Two models give two measurements of the same frame through the very
same code, which is how ``vision-check`` prices calibration error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from visionsync.geometry.camera import CameraModel
from visionsync.geometry.lens import Rectifier
from visionsync.perception.detect import ArucoMarkerDetector, BlobDetector, MarkerDetection
from visionsync.perception.markers import MarkerLayout
from visionsync.perception.pose import PointMeasurement, measure_blobs, measure_markers

__all__ = ["FrameObservation", "MarkerPipeline"]


@dataclass(frozen=True)
class FrameObservation:
    """What one frame gave through one camera model.

    Attributes:
        image: the rectified RGB image, shape (H', W', 3), uint8 (the frame itself when the
            model has no distortion).
        camera: the ideal pinhole of ``image`` (pose of the model, ``dist`` zero).
        detections: ArUco detections in ``image`` (pixels of ``image``).
        measurements: world position of every tracked point, by point name.
    """

    image: NDArray[np.uint8]
    camera: CameraModel
    detections: list[MarkerDetection]
    measurements: dict[str, PointMeasurement]


class MarkerPipeline:
    """Rectify, detect and measure the markers of ``layout`` in frames of one camera.

    Args:
        layout: the scene's markers.
        camera: the camera model the pipeline believes (true or calibrated).
        detector: the ArUco detector (shared between pipelines; it keeps no per-frame state
            other than the count of rejected ids).
        pnp: also compute the PnP estimate of planar markers.
    """

    def __init__(self, layout: MarkerLayout, camera: CameraModel, detector: ArucoMarkerDetector,
                 pnp: bool = True) -> None:
        self.layout = layout
        self.model = camera
        self.rectifier = Rectifier(camera)
        self.detector = detector
        self.pnp = pnp

    @property
    def camera(self) -> CameraModel:
        """The ideal pinhole the detections and measurements refer to."""
        return self.rectifier.pinhole

    def observe(self, frame: NDArray[np.uint8], t_capture: float) -> FrameObservation:
        """Measure every tracked point in one (distorted) frame of the camera."""
        image = self.rectifier.rectify(frame)
        dets = self.detector.detect(image)
        meas = measure_markers(self.layout, self.camera, dets, t_capture, pnp=self.pnp)
        return FrameObservation(image, self.camera, dets, meas)

    def observe_blobs(self, frame: NDArray[np.uint8], t_capture: float, detector: BlobDetector
                      ) -> dict[str, PointMeasurement]:
        """World position of every blob of the layout in one (distorted) frame rendered with the
        blob group (:func:`~visionsync.perception.pose.measure_blobs` on the rectified image)."""
        image = self.rectifier.rectify(frame)
        return measure_blobs(self.layout, self.camera, detector.detect(image), t_capture)
