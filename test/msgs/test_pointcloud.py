"""depth_to_pointcloud / pointcloud_to_xyz for both message flavours."""

from __future__ import annotations

import numpy as np
import pytest

from maskmvs_ros.msgs import AdapterError, BadInputReason, make_header
from maskmvs_ros.msgs.pointcloud import depth_to_pointcloud, depth_to_points, pointcloud_to_xyz

K_33 = np.array([[100.0, 0.0, 20.0], [0.0, 110.0, 15.0], [0.0, 0.0, 1.0]])


def test_back_projection_is_pinhole_inverse():
    depth_hw = np.full((30, 40), 2.0, np.float32)
    depth_hw[3, 5] = np.nan
    depth_hw[4, 6] = -1.0
    xyz = depth_to_points(depth_hw, K_33)
    assert xyz.shape == (30, 40, 3) and xyz.dtype == np.float32
    v, u = 10, 30
    np.testing.assert_allclose(xyz[v, u], [(u - 20.0) * 2.0 / 100.0, (v - 15.0) * 2.0 / 110.0, 2.0], rtol=1e-6)
    projected = K_33 @ xyz[v, u] / xyz[v, u, 2]
    np.testing.assert_allclose(projected[:2], [u, v], atol=1e-4)
    assert np.isnan(xyz[3, 5]).all() and np.isnan(xyz[4, 6]).all()
    assert np.isfinite(xyz).sum() == 3 * (30 * 40 - 2)


def test_round_trip_through_the_message(types):
    rng = np.random.default_rng(0)
    depth_hw = rng.uniform(0.5, 5.0, (12, 16)).astype(np.float32)
    depth_hw[0, 0] = np.nan
    msg = depth_to_pointcloud(depth_hw, K_33, make_header(1_500_000_123, "cam_optical", types), types)
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (12, 16, 12, 16 * 12)
    assert [f.name for f in msg.fields] == ["x", "y", "z"] and not msg.is_dense
    assert msg.header.frame_id == "cam_optical" and msg.header.stamp.nanosec == 500_000_123
    xyz = pointcloud_to_xyz(msg)
    np.testing.assert_array_equal(xyz, depth_to_points(depth_hw, K_33))
    np.testing.assert_array_equal(xyz[..., 2], depth_hw)


def test_bad_inputs(types):
    with pytest.raises(AdapterError, match="depth_hw shape"):
        depth_to_points(np.zeros(5, np.float32), K_33)
    with pytest.raises(AdapterError, match="K_33"):
        depth_to_points(np.ones((2, 2), np.float32), np.zeros((3, 3)))
    msg = depth_to_pointcloud(np.ones((4, 4), np.float32), K_33, make_header(0, "c", types), types)
    msg.data = types.uint8_data(np.zeros(10, np.uint8))
    with pytest.raises(AdapterError) as err:
        pointcloud_to_xyz(msg)
    assert err.value.reason is BadInputReason.TRUNCATED_DATA
