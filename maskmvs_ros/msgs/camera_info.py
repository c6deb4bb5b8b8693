"""``sensor_msgs/CameraInfo`` -> pinhole intrinsics, scaling and undistortion maps.

Pixel units throughout; the pixel convention is OpenCV's (integer
coordinates at pixel centres). Distortion coefficients act on normalised
image coordinates, so binning, ROI and scaling change K only (REP 104).

Supported ``distortion_model`` values: ``plumb_bob`` (k1 k2 p1 p2 [k3]),
``rational_polynomial`` (k1 k2 p1 p2 k3 k4 k5 k6) and ``equidistant``
(k1 k2 k3 k4, OpenCV fisheye). An empty or all-zero ``D`` means no
distortion whatever the model string says.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from maskmvs_ros.core.geometry.poses import scale_intrinsics
from maskmvs_ros.msgs.errors import BadInputReason, CameraInfoAdapterError
from maskmvs_ros.msgs.flavours import MessageTypes, copy_header
from maskmvs_ros.msgs.image import MAX_IMAGE_PIXELS

__all__ = [
    "DistortionModel",
    "Intrinsics",
    "Undistorter",
    "camera_info_to_intrinsics",
    "camera_info_from_K",
    "check_image_matches_info",
]


class DistortionModel(enum.Enum):
    """Lens model of an :class:`Intrinsics`; values are the ROS model strings."""

    NONE = ""
    PLUMB_BOB = "plumb_bob"
    RATIONAL_POLYNOMIAL = "rational_polynomial"
    EQUIDISTANT = "equidistant"


_COEFF_COUNTS = {
    DistortionModel.PLUMB_BOB: (4, 5),
    DistortionModel.RATIONAL_POLYNOMIAL: (8,),
    DistortionModel.EQUIDISTANT: (4,),
}


@dataclass(frozen=True)
class Undistorter:
    """Precomputed ``cv2.remap`` maps from a distorted image to a pinhole one.

    Attributes:
        intrinsics: the undistorted camera (new K, no distortion, same size).
        map1, map2: OpenCV remap maps (CV_16SC2 + CV_16UC1), or None when the
            source has no distortion (then :meth:`__call__` returns its input).
    """

    intrinsics: Intrinsics
    map1: np.ndarray | None
    map2: np.ndarray | None

    def __call__(self, image: np.ndarray, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
        """Undistort an (H, W[, C]) image; use ``cv2.INTER_NEAREST`` for depth."""
        if self.map1 is None:
            return image
        return cv2.remap(image, self.map1, self.map2, interpolation, borderMode=cv2.BORDER_CONSTANT)


@dataclass(frozen=True)
class Intrinsics:
    """Camera model of the images that come with one CameraInfo.

    Attributes:
        K_33: float64 pinhole matrix in pixels, after binning and ROI.
        D: float64 distortion coefficients (empty for none).
        model: the lens model of ``D``.
        width, height: image size in pixels, after binning and ROI.
    """

    K_33: np.ndarray
    D: np.ndarray
    model: DistortionModel
    width: int
    height: int

    @property
    def size_hw(self) -> tuple[int, int]:
        """(height, width) in pixels."""
        return (self.height, self.width)

    @property
    def has_distortion(self) -> bool:
        """True when D has a non-zero coefficient."""
        return self.model is not DistortionModel.NONE and bool(np.any(self.D != 0.0))

    def scaled(self, new_width: int, new_height: int) -> Intrinsics:
        """Intrinsics of this image resized to ``new_width`` x ``new_height`` px.

        Matches ``cv2.resize`` geometry (pixel centres aligned):
        ``fx' = fx * sx``, ``cx' = (cx + 0.5) * sx - 0.5`` with ``sx = new_width / width``
        (same for y). D is unchanged.
        """
        if new_width <= 0 or new_height <= 0:
            raise CameraInfoAdapterError(
                f"scaled size new_width={new_width} new_height={new_height} must be positive",
                BadInputReason.ZERO_SIZE,
            )
        K_33 = scale_intrinsics(self.K_33, (self.height, self.width), (int(new_height), int(new_width)))
        return dataclasses.replace(self, K_33=K_33, width=int(new_width), height=int(new_height))

    def undistorter(self, alpha: float | None = None) -> Undistorter:
        """Remap maps that remove the lens distortion (built once, reuse per frame).

        Args:
            alpha: None keeps K as the new camera matrix. Otherwise the new K
                comes from ``cv2.getOptimalNewCameraMatrix`` (0 = only valid
                pixels, 1 = all source pixels kept); for ``equidistant`` it is
                the ``balance`` of ``cv2.fisheye.estimateNewCameraMatrixForUndistortRectify``.
        """
        if not self.has_distortion:
            plain = dataclasses.replace(self, D=np.zeros(0), model=DistortionModel.NONE)
            return Undistorter(intrinsics=plain, map1=None, map2=None)
        size_wh = (self.width, self.height)
        eye_33 = np.eye(3)
        if self.model is DistortionModel.EQUIDISTANT:
            D_41 = self.D.reshape(4, 1)
            if alpha is None:
                new_K_33 = self.K_33.copy()
            else:
                new_K_33 = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(
                    self.K_33, D_41, size_wh, eye_33, balance=float(alpha)
                )
            map1, map2 = cv2.fisheye.initUndistortRectifyMap(self.K_33, D_41, eye_33, new_K_33, size_wh, cv2.CV_16SC2)
        else:
            if alpha is None:
                new_K_33 = self.K_33.copy()
            else:
                new_K_33, _ = cv2.getOptimalNewCameraMatrix(self.K_33, self.D, size_wh, float(alpha), size_wh)
            map1, map2 = cv2.initUndistortRectifyMap(self.K_33, self.D, eye_33, new_K_33, size_wh, cv2.CV_16SC2)
        plain = dataclasses.replace(
            self, K_33=np.asarray(new_K_33, dtype=np.float64), D=np.zeros(0), model=DistortionModel.NONE
        )
        return Undistorter(intrinsics=plain, map1=map1, map2=map2)


def _bad(message: str, reason: BadInputReason = BadInputReason.BAD_INTRINSICS) -> CameraInfoAdapterError:
    return CameraInfoAdapterError(message, reason)


def _check_K(K_33: np.ndarray, field: str) -> None:
    if not np.any(K_33):
        raise _bad(f"CameraInfo.{field} is all zeros (uncalibrated camera): {K_33.ravel().tolist()}")
    for name, value in (("fx", K_33[0, 0]), ("fy", K_33[1, 1])):
        if not np.isfinite(value) or value <= 0.0:
            raise _bad(f"CameraInfo.{field} focal length {name}={value} must be finite and positive")
    if not np.all(np.isfinite(K_33)):
        raise _bad(f"CameraInfo.{field} has non-finite entries: {K_33.ravel().tolist()}")


def _distortion(model_name: str, D: np.ndarray) -> tuple[DistortionModel, np.ndarray]:
    if not np.all(np.isfinite(D)):
        raise _bad(f"CameraInfo.d has non-finite entries: {D.tolist()}")
    if D.size == 0 or not np.any(D):
        return DistortionModel.NONE, np.zeros(0)
    try:
        model = DistortionModel(model_name)
    except ValueError:
        model = DistortionModel.NONE
    if model is DistortionModel.NONE:
        raise _bad(
            f"CameraInfo.distortion_model={model_name!r} is not supported with non-zero d; expected one of "
            f"{[m.value for m in _COEFF_COUNTS]}",
            BadInputReason.UNSUPPORTED_DISTORTION,
        )
    if D.size not in _COEFF_COUNTS[model]:
        raise _bad(
            f"CameraInfo.d has len={D.size} for distortion_model={model_name!r}; expected {_COEFF_COUNTS[model]}",
            BadInputReason.UNSUPPORTED_DISTORTION,
        )
    return model, D.copy()


def camera_info_to_intrinsics(msg: Any, rectified: bool = False, max_pixels: int = MAX_IMAGE_PIXELS) -> Intrinsics:
    """Intrinsics of the images published with ``msg`` (REP 104).

    Binning (0 means 1) divides focal lengths and principal point; the ROI
    (full-resolution pixels, all zeros = full image) shifts the principal
    point, as image_geometry does: ``cx' = (cx - roi.x_offset) / binning_x``.
    The image size becomes ``roi.width // binning_x`` x ``roi.height // binning_y``.

    Args:
        msg: a CameraInfo of either flavour.
        rectified: the images are already rectified (``image_rect``): take K
            from ``P[:, :3]`` and no distortion.
        max_pixels: largest ``width * height`` accepted (checked before any
            undistortion map is built).

    Raises:
        CameraInfoAdapterError: zero size, more than ``max_pixels``, K (or P)
            all zeros, non-finite or non-positive focal length, bad ROI or
            binning, unsupported distortion.
    """
    width, height = int(msg.width), int(msg.height)
    if width <= 0 or height <= 0:
        raise _bad(f"CameraInfo size width={width} height={height} is empty", BadInputReason.ZERO_SIZE)
    if width * height > max_pixels:
        raise _bad(
            f"CameraInfo size width={width} height={height} is {width * height} pixels, more than "
            f"max_image_pixels={max_pixels}",
            BadInputReason.TOO_LARGE,
        )
    if rectified:
        K_33 = np.asarray(msg.p, dtype=np.float64).reshape(3, 4)[:, :3].copy()
        _check_K(K_33, "p")
        model, D = DistortionModel.NONE, np.zeros(0)
    else:
        K_33 = np.asarray(msg.k, dtype=np.float64).reshape(3, 3).copy()
        _check_K(K_33, "k")
        model, D = _distortion(str(msg.distortion_model), np.asarray(msg.d, dtype=np.float64).reshape(-1))

    bin_x, bin_y = max(int(msg.binning_x), 1), max(int(msg.binning_y), 1)
    roi = msg.roi
    x_off, y_off, roi_w, roi_h = int(roi.x_offset), int(roi.y_offset), int(roi.width), int(roi.height)
    if roi_w == 0 or roi_h == 0:
        x_off, y_off, roi_w, roi_h = 0, 0, width, height
    if x_off + roi_w > width or y_off + roi_h > height:
        raise _bad(
            f"CameraInfo.roi x_offset={x_off} y_offset={y_off} width={roi_w} height={roi_h} exceeds "
            f"the image width={width} height={height}"
        )
    out_w, out_h = roi_w // bin_x, roi_h // bin_y
    if out_w <= 0 or out_h <= 0:
        raise _bad(
            f"CameraInfo binning_x={bin_x} binning_y={bin_y} leaves an empty image from roi {roi_w}x{roi_h}",
            BadInputReason.ZERO_SIZE,
        )
    K_33[0, 2] -= x_off
    K_33[1, 2] -= y_off
    K_33[0, :] /= bin_x
    K_33[1, :] /= bin_y
    return Intrinsics(K_33=K_33, D=D, model=model, width=out_w, height=out_h)


def check_image_matches_info(image_msg: Any, intrinsics: Intrinsics) -> None:
    """Raise ``CameraInfoAdapterError(SIZE_MISMATCH)`` unless the image has the intrinsics' size."""
    height, width = int(image_msg.height), int(image_msg.width)
    if (height, width) != intrinsics.size_hw:
        raise _bad(
            f"Image height={height} width={width} differs from the CameraInfo image size "
            f"height={intrinsics.height} width={intrinsics.width} (after binning and ROI)",
            BadInputReason.SIZE_MISMATCH,
        )


def camera_info_from_K(
    K_33: np.ndarray,
    width: int,
    height: int,
    header: Any,
    types: MessageTypes,
    D: Sequence[float] = (),
    distortion_model: str = "plumb_bob",
) -> Any:
    """A CameraInfo of ``types`` with ``K``, ``R = I``, ``P = [K | 0]``, no binning, full ROI.

    ``header`` is copied; ``K_33`` is in pixels for ``width`` x ``height``.
    """
    K_33 = np.asarray(K_33, dtype=np.float64)
    if K_33.shape != (3, 3):
        raise _bad(f"K_33 shape={K_33.shape}; expected (3, 3)", BadInputReason.BAD_ARRAY)
    P_34 = np.zeros((3, 4))
    P_34[:, :3] = K_33
    return types.CameraInfo(
        header=copy_header(header, types),
        height=int(height),
        width=int(width),
        distortion_model=str(distortion_model),
        d=types.float64_data(D, fixed_size=False),
        k=types.float64_data(K_33, fixed_size=True),
        r=types.float64_data(np.eye(3), fixed_size=True),
        p=types.float64_data(P_34, fixed_size=True),
        binning_x=0,
        binning_y=0,
        roi=types.RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    )
