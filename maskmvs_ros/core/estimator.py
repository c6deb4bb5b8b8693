"""The one depth estimator that the node, replay, demo, training eval and bench all call.

``DepthEstimator.estimate(ref, neighbours)`` takes a reference
:class:`~maskmvs_ros.types.PosedImage` and neighbour PosedImages (any size,
each with its own pixel intrinsics and camera-to-world pose in metres),
resizes them to the network resolution (scaling K to match), uploads the
uint8 images and the geometry once (pinned, non-blocking on CUDA), takes
each image's channel statistics and normalises the reference on the device
(the neighbours when a warp reads them normalised), warps every neighbour through every plane
(:func:`~maskmvs_ros.core.geometry.warp.warp_images_to_planes`: OpenCV on
the CPU, one batched ``grid_sample`` elsewhere) and runs the selected method under
``torch.inference_mode`` at the configured precision. It returns metric depth
at network resolution with the matching K, brought back in one
device-to-host copy; the loop has no other host synchronisation. With
``test_time_flip`` the mirrored views (:func:`mirror_view`) take a second
upload and pass.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import cv2
import numpy as np
import torch

from maskmvs_ros.core.device import default_threads, resolve_device
from maskmvs_ros.core.estimator_config import EstimatorConfig, Method, ModelConfig, ThreadMode, resolve_planes
from maskmvs_ros.core.geometry.poses import (
    MIRROR_X_44,
    check_intrinsics,
    check_pose,
    mirror_intrinsics,
    relative_pose,
    scale_intrinsics,
)
from maskmvs_ros.core.geometry.warp import warp_images_to_planes
from maskmvs_ros.core.images import SourceImages, image_stats, normalise_images
from maskmvs_ros.core.methods import DepthMethod, MaskMVSMethod, MethodOutput, PlaneSweepMethod
from maskmvs_ros.core.methods.maskmvs import inside_count, view_coverage
from maskmvs_ros.core.model import default_weights_path, load_weights
from maskmvs_ros.core.planes import AdaptivePlanes, inverse_depth_planes, spacing_of
from maskmvs_ros.core.precision import Precision, resolve_precision
from maskmvs_ros.core.scale_fit import ScaleFit, photometric_scale_map
from maskmvs_ros.errors import ConfigError, EstimatorError, GeometryError, WeightsError
from maskmvs_ros.types import PosedImage

__all__ = ["DepthEstimator", "DepthResult", "mirror_view", "resize_view"]


@dataclass(frozen=True)
class DepthResult:
    """Estimator output at network resolution (H, W).

    Attributes:
        depth_hw: float32 metric depth (m), dense and finite.
        inv_depth_hw: float32 inverse depth (1/m).
        masks_dhw: float32 P(depth <= d_i) per plane.
        confidence_hw: float32 in [0, 1].
        K_33: intrinsics (px) of the output resolution.
        planes_m: plane depths (m).
    """

    depth_hw: np.ndarray
    inv_depth_hw: np.ndarray
    masks_dhw: np.ndarray
    confidence_hw: np.ndarray
    K_33: np.ndarray
    planes_m: np.ndarray


def resize_view(view: PosedImage, height: int, width: int) -> PosedImage:
    """Resize a view's image to ``height x width`` px and scale its K to match."""
    img = np.asarray(view.image_hw3)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise EstimatorError(f"image_hw3: expected uint8 (H, W, 3), got {img.dtype} {img.shape}")
    h, w = img.shape[:2]
    if (h, w) == (height, width):
        return view
    interp = cv2.INTER_AREA if h > height else cv2.INTER_LINEAR
    out = cv2.resize(img, (width, height), interpolation=interp)
    K = scale_intrinsics(view.K_33, (h, w), (height, width))
    return PosedImage(out, K, view.world_T_cam, view.stamp_ns)


def mirror_view(view: PosedImage) -> PosedImage:
    """The view flipped left-right: column ``u`` becomes ``W - 1 - u`` (pixel centres).

    K follows (``cx -> W - 1 - cx``, the skew changes sign) and the pose becomes
    ``MIRROR_X_44 @ world_T_cam @ MIRROR_X_44``: the camera in the world mirrored
    in its x axis, a proper rigid pose. Mirrored views see the mirrored scene, with
    the same depth (m) at mirrored pixels and the same relative poses, mirrored.
    """
    img = np.asarray(view.image_hw3)
    K = mirror_intrinsics(view.K_33, img.shape[1])
    world_T_cam = MIRROR_X_44 @ np.asarray(view.world_T_cam, dtype=np.float64) @ MIRROR_X_44
    return PosedImage(np.ascontiguousarray(img[:, ::-1]), K, world_T_cam, view.stamp_ns)


_MAX_PP_OFFSET = 0.2
"""Largest principal-point offset from the image centre, as a share of width / height."""


def _mean_with_mirrored(out: MethodOutput, mirrored: MethodOutput) -> MethodOutput:
    """The mean of an output and that of the mirrored views (flipped back): inverse depth, masks, confidence."""
    return MethodOutput(
        inv_depth_b1hw=0.5 * (out.inv_depth_b1hw.float() + mirrored.inv_depth_b1hw.float().flip(-1)),
        masks_bdhw=0.5 * (out.masks_bdhw.float() + mirrored.masks_bdhw.float().flip(-1)),
        confidence_b1hw=0.5 * (out.confidence_b1hw.float() + mirrored.confidence_b1hw.float().flip(-1)),
    )


def _check_view(view: PosedImage, name: str) -> None:
    img = np.asarray(view.image_hw3)
    if img.ndim != 3 or img.shape[2] != 3 or img.size == 0:
        raise EstimatorError(f"{name}.image_hw3: expected a non-empty (H, W, 3) image, got shape {img.shape}")
    try:
        K = check_intrinsics(view.K_33, f"{name}.K_33")
        check_pose(view.world_T_cam, f"{name}.world_T_cam")
    except GeometryError as err:
        raise EstimatorError(str(err)) from err
    h, w = img.shape[:2]
    cx, cy = K[0, 2], K[1, 2]
    # Real principal points sit near the image centre; one far off it (e.g. the K
    # of a 640x480 camera sent with a 320x240 image) means K and image disagree.
    if abs(cx - (w - 1) / 2) > _MAX_PP_OFFSET * w or abs(cy - (h - 1) / 2) > _MAX_PP_OFFSET * h:
        raise EstimatorError(
            f"{name}: K principal point ({cx:.1f}, {cy:.1f}) px is more than {_MAX_PP_OFFSET:.0%} of the size "
            f"away from the centre of the {w}x{h} image; K does not belong to this image size"
        )


class DepthEstimator:
    """Metric depth from a reference view and posed neighbours.

    Build it with :meth:`from_config`; it holds the method, the planes, the
    network resolution, the device and the precision, loaded once.
    ``warp`` is the plane-sweep warp of :class:`~maskmvs_ros.core.images.SourceImages`
    (:func:`~maskmvs_ros.core.geometry.warp.warp_images_to_planes`). ``workers`` > 0
    runs a ``maskmvs`` method per neighbour on that many threads, each op
    single-threaded (thread mode ``neighbours``); 0 runs one batched pass on
    ``intra_op_threads`` torch threads (0 = leave torch's setting).
    """

    def __init__(
        self,
        method: DepthMethod,
        planes_m: np.ndarray,
        height: int,
        width: int,
        device: torch.device,
        model_config: ModelConfig | None = None,
        weights_path: Path | None = None,
        precision: Precision = Precision.FP32,
        adaptive: bool = False,
        workers: int = 0,
        intra_op_threads: int = 0,
        scale_fit: ScaleFit | None = None,
        test_time_flip: bool = False,
    ) -> None:
        self.method = method
        self.precision = precision
        self.warp = warp_images_to_planes
        self.planes_m = np.asarray(planes_m, dtype=np.float64)
        self.adaptive = AdaptivePlanes(self.planes_m) if adaptive else None
        self.height = int(height)
        self.width = int(width)
        self.device = device
        self.model_config = model_config
        self.weights_path = weights_path
        self._planes_t = torch.as_tensor(self.planes_m, dtype=torch.float32, device=device)
        self.min_depth_m = model_config.min_depth_m if model_config else 0.1
        self.max_depth_m = model_config.max_depth_m if model_config else 100.0
        self.workers = int(workers) if isinstance(method, MaskMVSMethod) else 0
        self.intra_op_threads = 1 if self.workers else int(intra_op_threads)
        self._pool = ThreadPoolExecutor(self.workers, "maskmvs-neighbour") if self.workers > 1 else None
        self.scale_fit = scale_fit
        self.test_time_flip = bool(test_time_flip)

    @classmethod
    def from_config(cls, config: EstimatorConfig) -> DepthEstimator:
        """Load the method (and weights) on the configured device."""
        config.validate()
        device = resolve_device(config.device)
        threads = config.threads or default_threads()
        mode = config.thread_mode
        if mode is ThreadMode.AUTO:
            mode = ThreadMode.NEIGHBOURS if device.type == "cpu" and config.method is Method.MASKMVS else ThreadMode.OPS
        workers = threads if mode is ThreadMode.NEIGHBOURS else 0
        adaptive = config.planes == "adaptive"
        fit = None
        if config.scale_fit:
            grid_hw = (config.scale_fit_rows, config.scale_fit_cols)
            fit = ScaleFit(
                config.scale_fit,
                grid_hw=grid_hw,
                prior_pixels=config.scale_fit_prior_px,
                gain_ref=config.scale_fit_gain_ref,
                window=config.scale_fit_window,
                contrast_floor=config.scale_fit_contrast_floor,
                min_gain=config.scale_fit_min_gain,
            )
        # OpenCV (resizing, undistortion) runs in the calling thread, so that it
        # never competes with torch's threads for the cores.
        cv2.setNumThreads(1)
        if config.method is Method.PLANESWEEP:
            planes = _planes(config, config.num_planes, inverse_depth_planes)
            h, w = config.height or 240, config.width or 320
            sweep = PlaneSweepMethod(config.cost, config.window)
            return cls(
                sweep,
                planes,
                h,
                w,
                device,
                adaptive=adaptive,
                intra_op_threads=threads,
                scale_fit=fit,
                test_time_flip=config.test_time_flip,
            )
        precision = resolve_precision(config.precision, device)
        path = Path(config.weights) if config.weights else default_weights_path()
        if not path.is_file():
            raise WeightsError(
                f"weights: {str(path)!r} does not exist"
                + ("" if config.weights else " (no shipped weights in this install; use method: planesweep)")
            )
        model = load_weights(path)
        mc = model.config
        h, w = config.height or mc.height, config.width or mc.width
        planes = (
            np.asarray(mc.planes_m)
            if config.planes == "auto"
            else _planes(config, mc.num_planes, spacing_of(mc.planes_m))
        )
        if planes.size != mc.num_planes:
            raise ConfigError(
                f"planes: {config.planes!r} gives {planes.size} planes; the weights {str(path)!r} "
                f"were trained with {mc.num_planes}"
            )
        method = MaskMVSMethod(model, precision, device, compile=config.compile)
        return cls(
            method, planes, h, w, device, mc, path, precision, adaptive, workers, threads, fit, config.test_time_flip
        )

    @property
    def name(self) -> str:
        """The method name (``maskmvs`` or ``planesweep``)."""
        return self.method.name

    @property
    def warp_dtype(self) -> torch.dtype:
        """The dtype :attr:`warp` delivers samples in: what the method reads (bf16 for bf16 MaskNet input)."""
        return cast(torch.dtype, getattr(self.method, "warp_dtype", torch.float32))

    def sweep_warp(
        self, src: SourceImages, K_b33: torch.Tensor, src_T_ref_bn44: torch.Tensor, K_src_bn33: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """:attr:`warp` of neighbour views onto the current planes, in :attr:`warp_dtype` (warped, valid)."""
        return self.warp(src, K_b33, src_T_ref_bn44, self._planes_t, K_src_bn33, dtype=self.warp_dtype)

    def reset_planes(self) -> None:
        """Return adaptive planes to their initial set (tracking loss, keyframe reset)."""
        if self.adaptive is not None:
            self.adaptive.reset()
            self.planes_m = self.adaptive.current_m.copy()
            self._planes_t = torch.as_tensor(self.planes_m, dtype=torch.float32, device=self.device)

    def describe(self) -> str:
        """One line for start-up logs: method, weights, planes, resolution, device."""
        planes = ", ".join(f"{d:.2f}" for d in self.planes_m) + (" (adaptive)" if self.adaptive else "")
        weights = str(self.weights_path) if self.weights_path else "none"
        return (
            f"method={self.name} weights={weights} planes[{len(self.planes_m)}]=[{planes}] m "
            f"resolution={self.width}x{self.height} device={self.device} precision={self.precision.value} "
            f"threads={self.threads_description()} "
            f"{self._scale_fit_description()} "
            f"test_time_flip={'on' if self.test_time_flip else 'off'}"
        )

    def _scale_fit_description(self) -> str:
        """``scale_fit=...`` tokens of :meth:`describe`."""
        fit = self.scale_fit
        if fit is None:
            return "scale_fit=off"
        rows, cols = fit.grid_hw
        local = f"{fit.window}px/{fit.contrast_floor:g}" if fit.window else "off"
        return (
            f"scale_fit={fit.scale_range:g} scale_fit_cells={rows}x{cols} scale_fit_prior_px={fit.prior_pixels:g} "
            f"scale_fit_gain_ref={fit.gain_ref:g} scale_fit_local={local} scale_fit_min_gain={fit.min_gain:g}"
        )

    def use_threads(self) -> None:
        """Set torch's thread count to this estimator's (another estimator in the process may have changed it)."""
        if self.intra_op_threads and torch.get_num_threads() != self.intra_op_threads:
            torch.set_num_threads(self.intra_op_threads)

    def threads_description(self) -> str:
        """The threading in a few words, e.g. ``2 x neighbours`` or ``2 x ops``."""
        if self.workers:
            return f"{self.workers} x neighbours"
        return f"{self.intra_op_threads or torch.get_num_threads()} x ops"

    def prepare(self, view: PosedImage) -> PosedImage:
        """Resize a view to network resolution (the keyframe buffer stores these)."""
        _check_view(view, "view")
        return resize_view(view, self.height, self.width)

    def estimate(self, ref: PosedImage, neighbours: Sequence[PosedImage], advance_planes: bool = True) -> DepthResult:
        """Depth of ``ref`` from ``neighbours`` (at least one); see the module docstring.

        Adaptive planes then follow its depth, unless ``advance_planes`` is
        false (a frame from before a keyframe reset must not seed the new chain).
        """
        if len(neighbours) == 0:
            raise EstimatorError("neighbours: need at least 1 neighbour view, got 0")
        _check_view(ref, "ref")
        for i, n in enumerate(neighbours):
            _check_view(n, f"neighbours[{i}]")
        r = resize_view(ref, self.height, self.width)
        ns = [resize_view(n, self.height, self.width) for n in neighbours]
        self.use_threads()
        with torch.inference_mode():
            ref_b3hw, src, K_b33, K_src_bn33, src_T_ref_bn44 = self.inputs(r, ns)
            out = self._infer(ref_b3hw, src, K_b33, K_src_bn33, src_T_ref_bn44)
            if self.test_time_flip:
                mirrored_inputs = self.inputs(mirror_view(r), [mirror_view(n) for n in ns])
                out = _mean_with_mirrored(out, self._infer(*mirrored_inputs))
            inv = out.inv_depth_b1hw[0].float()
            if self.scale_fit is not None:
                scale_b1hw = photometric_scale_map(
                    ref_b3hw, src.normalised_bn3hw, K_b33, K_src_bn33, src_T_ref_bn44, inv[None], self.scale_fit
                )
                inv = inv / scale_b1hw[0]
            depth = (1.0 / inv.clamp_min(1.0 / self.max_depth_m)).clamp(self.min_depth_m, self.max_depth_m)
            # One device-to-host copy: depth, inverse depth, confidence, masks.
            host_chw = torch.cat([depth, inv, out.confidence_b1hw[0].float(), out.masks_bdhw[0].float()]).cpu().numpy()
        planes_used = self.planes_m.copy()
        if advance_planes:
            self._advance_planes(host_chw[0])
        return DepthResult(
            depth_hw=host_chw[0],
            inv_depth_hw=host_chw[1],
            masks_dhw=host_chw[3:],
            confidence_hw=host_chw[2],
            K_33=r.K_33.copy(),
            planes_m=planes_used,
        )

    def _infer(
        self,
        ref_b3hw: torch.Tensor,
        src: SourceImages,
        K_b33: torch.Tensor,
        K_src_bn33: torch.Tensor,
        src_T_ref_bn44: torch.Tensor,
    ) -> MethodOutput:
        """The method's output for the device inputs of :meth:`inputs` (warp and networks)."""
        if self.workers:
            masks, coverage = self._sweep_per_neighbour(ref_b3hw, src, K_b33, K_src_bn33, src_T_ref_bn44)
            return cast(MaskMVSMethod, self.method).infer_from_masks(ref_b3hw, masks, coverage, self._planes_t)
        warped, valid = self.sweep_warp(src, K_b33, src_T_ref_bn44, K_src_bn33)
        return self.method.infer(ref_b3hw, warped, valid, self._planes_t)

    def _sweep_per_neighbour(
        self,
        ref_b3hw: torch.Tensor,
        src: SourceImages,
        K_b33: torch.Tensor,
        K_src_bn33: torch.Tensor,
        src_T_ref_bn44: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Thread mode ``neighbours``: one task per neighbour (warp + MaskNet) on the pool.

        Every neighbour is its own batch-1 pass whatever the number of
        workers, and the masks are averaged in neighbour order, so the result
        does not depend on ``workers``. Returns the masks (B, D, H, W) and
        the views' coverage (B, 1, H, W).
        """
        method = cast(MaskMVSMethod, self.method)

        def one(n: int) -> tuple[torch.Tensor, torch.Tensor]:
            with torch.inference_mode():
                sl = slice(n, n + 1)
                warped, valid = self.sweep_warp(src.neighbours(sl), K_b33, src_T_ref_bn44[:, sl], K_src_bn33[:, sl])
                return method.masks(ref_b3hw, warped), inside_count(valid)

        N = src.images_bnhw3.shape[1]
        if self._pool is None:
            parts = [one(n) for n in range(N)]
        else:
            futures = [self._pool.submit(one, n) for n in range(1, N)]
            parts = [one(0)] + [f.result() for f in futures]
        masks_bdhw = torch.stack([m for m, _ in parts]).mean(dim=0) if N > 1 else parts[0][0]
        inside_bhw = parts[0][1] if N == 1 else torch.stack([c for _, c in parts]).sum(dim=0)
        return masks_bdhw, view_coverage(inside_bhw, N * self._planes_t.numel())

    def restore(self, result: DepthResult, advance_planes: bool = True) -> None:
        """Make the state change :meth:`estimate` made when it returned ``result`` (a resumed replay).

        ``advance_planes`` as :meth:`estimate` had it.

        Raises:
            EstimatorError: ``result`` was estimated on other planes than the current ones.
        """
        if not np.array_equal(result.planes_m, self.planes_m):
            raise EstimatorError(
                f"restore: the result's planes {result.planes_m.tolist()} m differ from the "
                f"current planes {self.planes_m.tolist()} m"
            )
        if advance_planes:
            self._advance_planes(result.depth_hw)

    def _advance_planes(self, depth_hw: np.ndarray) -> None:
        """Adaptive planes follow each estimate's depth (m)."""
        if self.adaptive is not None:
            self.planes_m = self.adaptive.update(depth_hw).copy()
            self._planes_t = torch.as_tensor(self.planes_m, dtype=torch.float32, device=self.device)

    def inputs(
        self, ref: PosedImage, neighbours: Sequence[PosedImage]
    ) -> tuple[torch.Tensor, SourceImages, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Device tensors for views at network resolution.

        They are ``ref_b3hw`` (normalised), ``src`` (the neighbours' uint8 images and statistics,
        :class:`~maskmvs_ros.core.images.SourceImages`), ``K_b33``, ``K_src_bn33`` (px) and
        ``src_T_ref_bn44`` (m).

        The uint8 images and the float64 geometry (``K_ref``, every ``K_src``,
        every ``src_T_ref``) go to the device in one copy each, from pinned
        memory and non-blocking on CUDA; the statistics and normalisation run on the device.
        """
        N = len(neighbours)
        images = torch.from_numpy(np.stack([ref.image_hw3] + [n.image_hw3 for n in neighbours]))
        geometry = torch.from_numpy(
            np.concatenate(
                [np.asarray(ref.K_33, dtype=np.float64).ravel()]
                + [np.asarray(n.K_33, dtype=np.float64).ravel() for n in neighbours]
                + [relative_pose(ref.world_T_cam, n.world_T_cam).ravel() for n in neighbours]
            )
        )
        if self.device.type == "cuda":
            images = images.pin_memory().to(self.device, non_blocking=True)
            geometry = geometry.pin_memory().to(self.device, non_blocking=True)
        mean, std = image_stats(images)
        return (
            normalise_images(images[:1], (mean[:1], std[:1])),
            SourceImages(images[1:].unsqueeze(0), mean[1:].unsqueeze(0), std[1:].unsqueeze(0)),
            geometry[:9].view(1, 3, 3),
            geometry[9 : 9 + 9 * N].view(1, N, 3, 3),
            geometry[9 + 9 * N :].view(1, N, 4, 4),
        )


def _planes(config: EstimatorConfig, num_planes: int, spacing: Callable[[float, float, int], np.ndarray]) -> np.ndarray:
    """The configured plane set with ``num_planes`` planes where it is generated (m).

    ``adaptive`` starts from ``spacing`` (the weights' :func:`~maskmvs_ros.core.planes.spacing_of`,
    inverse depth for ``planesweep``) over ``plane_min/max_depth_m``.
    """
    if config.planes in ("auto", "adaptive"):
        return spacing(config.plane_min_depth_m, config.plane_max_depth_m, num_planes)
    return resolve_planes(config.planes, config.plane_min_depth_m, config.plane_max_depth_m, num_planes)
