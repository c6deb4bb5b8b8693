"""``python -m maskmvs_ros.data.synthetic``: the generator's speed check (320x240, one thread).

Run with ``OMP_NUM_THREADS=1`` so that no library starts worker threads.
"""

from maskmvs_ros.data.synthetic.scene import DepthProfile
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, measure_fps
from maskmvs_ros.data.synthetic.trajectories import TrajectoryKind

for profile in DepthProfile:
    for kind in TrajectoryKind:
        for blur in (0.0, 0.5):
            config = SyntheticConfig(frames=61, profile=profile, trajectory=kind, seed=1, motion_blur=blur)
            fps = measure_fps(config)
            print(
                f"{profile.value:8s} {kind.value:9s} motion_blur={blur:.1f} {fps:6.1f} frames/s "
                f"at {config.width}x{config.height}, one thread"
            )
