"""Synthetic posed RGB-D sequences with exact depth (ROS-free).

* :mod:`~maskmvs_ros.data.synthetic.textures`: periodic procedural texture tiles.
* :mod:`~maskmvs_ros.data.synthetic.scene`: analytic scenes (rectangles, boxes,
  spheres) and their procedural sampling (``Scene.sample``).
* :mod:`~maskmvs_ros.data.synthetic.render`: vectorised ray casting (z-depth, RGB).
* :mod:`~maskmvs_ros.data.synthetic.trajectories`: seeded camera trajectories.
* :mod:`~maskmvs_ros.data.synthetic.sequence`: :class:`SyntheticConfig` and
  :func:`generate_sequence`, yielding :class:`maskmvs_ros.types.SequenceFrame`.

World frame: z up, metres; cameras in the optical convention (x right,
y down, z forward); poses are camera-to-world.
"""

from maskmvs_ros.data.synthetic.render import RayHits, raycast, render, render_views, shade, to_uint8
from maskmvs_ros.data.synthetic.scene import (
    PROFILES,
    DepthProfile,
    Material,
    Rect,
    Scene,
    Sphere,
    fronto_parallel_plane_scene,
)
from maskmvs_ros.data.synthetic.sequence import (
    SyntheticConfig,
    generate_sequence,
    measure_fps,
    pinhole_K,
    sequence_setup,
)
from maskmvs_ros.data.synthetic.textures import TextureKind, gradient_energy, make_texture
from maskmvs_ros.data.synthetic.trajectories import (
    Trajectory,
    TrajectoryKind,
    apply_tracking_loss,
    default_tracking_loss,
    make_trajectory,
    trajectory_poses,
)

__all__ = [
    "PROFILES",
    "DepthProfile",
    "Material",
    "RayHits",
    "Rect",
    "Scene",
    "Sphere",
    "SyntheticConfig",
    "TextureKind",
    "Trajectory",
    "TrajectoryKind",
    "apply_tracking_loss",
    "default_tracking_loss",
    "fronto_parallel_plane_scene",
    "generate_sequence",
    "gradient_energy",
    "make_texture",
    "make_trajectory",
    "measure_fps",
    "pinhole_K",
    "raycast",
    "render",
    "render_views",
    "sequence_setup",
    "shade",
    "to_uint8",
    "trajectory_poses",
]
