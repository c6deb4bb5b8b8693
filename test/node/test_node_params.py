"""Node parameters: start-up validation (exit code, one clear line) and live changes over the parameter services."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
import yaml
from conftest import REPO
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
from rclpy.parameter import Parameter

from maskmvs_ros.node import large_images_profile
from maskmvs_ros.stream.params import PARAMS

DOMAIN = int(os.environ["ROS_DOMAIN_ID"])  # the run's own domain (the Makefile or the caller sets it)


def _params_file(tmp_path, **values):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"maskmvs_node": {"ros__parameters": values}}))
    return path


@pytest.mark.timeout(120)
@pytest.mark.parametrize(
    "file_values, cli, name",
    [
        ({"min_confidence": 1.5}, {}, "min_confidence"),  # out of range
        ({"min_confidense": 0.5}, {}, "min_confidense"),  # unknown (typo)
        ({"num_planes": "many"}, {}, "num_planes"),  # wrong type
        ({}, {"output_resolution": "huge"}, "output_resolution"),  # not a choice, from the command line
        ({}, {"camera_extrinsic": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}, "camera_extrinsic"),  # zero quaternion
    ],
    ids=["range", "unknown", "type", "choice", "extrinsic"],
)
def test_bad_parameter_fails_startup(file_values, cli, name, start_node, fast_params, tmp_path):
    node = start_node({**fast_params, **cli}, DOMAIN, _params_file(tmp_path, **file_values))
    rc = node.wait(timeout=90)
    log = node.stderr
    assert rc == 2, log
    assert "Traceback" not in log, log
    errors = [line for line in log.splitlines() if "[ERROR]" in line]
    assert len(errors) == 1 and f"parameter {name}" in errors[0], log


@pytest.mark.timeout(60)
@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cuda_without_cuda_fails_startup(start_node, fast_params):
    node = start_node({**fast_params, "device": "cuda"}, DOMAIN)
    assert node.wait(timeout=50) == 2
    log = node.stderr
    assert "Traceback" not in log and "device" in log and "CUDA is not available" in log, log


def _call(harness, client, request, timeout=10.0):
    assert client.wait_for_service(timeout_sec=30.0), f"{client.srv_name} not available"
    future = client.call_async(request)
    assert harness.wait_until(future.done, timeout), f"{client.srv_name} did not answer"
    return future.result()


def _set(harness, client, name, value):
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return _call(harness, client, request).results[0]


@pytest.mark.timeout(150)
def test_live_parameters(start_node, make_harness, fast_params, textured_frames):
    node = start_node(fast_params, DOMAIN)
    harness = make_harness(DOMAIN)
    set_client = harness.node.create_client(SetParameters, "/maskmvs_node/set_parameters")
    get_client = harness.node.create_client(GetParameters, "/maskmvs_node/get_parameters")
    harness.wait_for_node(node)

    # every parameter is declared with a description; the live ones are not read-only
    describe = harness.node.create_client(DescribeParameters, "/maskmvs_node/describe_parameters")
    descriptors = _call(harness, describe, DescribeParameters.Request(names=[p.name for p in PARAMS])).descriptors
    for spec, desc in zip(PARAMS, descriptors):
        assert desc.description == spec.description and desc.read_only == (not spec.live), spec.name
    by_name = {d.name: d for d in descriptors}
    assert by_name["min_confidence"].floating_point_range[0].to_value == 1.0
    assert by_name["num_planes"].integer_range[0].from_value == 2

    harness.play(textured_frames[:20], 10.0)
    harness.wait_idle(20)
    before = harness.outputs()
    assert before and all(np.isfinite(r.depth_hw).all() for r in before.values())  # min_confidence 0: dense

    bad = _set(harness, set_client, "min_confidence", 1.5)
    assert not bad.successful and "min_confidence" in bad.reason
    not_live = _set(harness, set_client, "num_planes", 32)
    assert not not_live.successful
    bad_pair = _set(harness, set_client, "min_baseline_m", 0.9)  # not below max_baseline_m 0.5
    assert not bad_pair.successful and "min_baseline_m" in bad_pair.reason
    assert _set(harness, set_client, "keyframe_min_distance", 0.05).successful
    good = _set(harness, set_client, "min_confidence", 0.7)
    assert good.successful, good.reason
    got = _call(harness, get_client, GetParameters.Request(names=["min_confidence", "num_planes"])).values
    assert got[0].double_value == 0.7 and got[1].integer_value == 16

    harness.play(textured_frames[20:], 10.0)
    harness.wait_idle(len(textured_frames))
    after = {s: r for s, r in harness.outputs().items() if s not in before}
    assert after, "no depth after the change"
    for rec in after.values():
        low = rec.confidence_hw < 0.7
        assert low.any(), "the test needs some low-confidence pixels"
        np.testing.assert_array_equal(np.isnan(rec.depth_hw), low)  # the new threshold took effect
    assert node.stop() == 0


@pytest.mark.timeout(120)
def test_old_parameter_names_still_start_the_node_with_a_warning(start_node, make_harness, fast_params, tmp_path):
    """A params file of an earlier release (``max_age``, ``pose_wait``) applies to the new names."""
    old = {"max_age": 15.0, "pose_wait": 0.3}
    node = start_node(fast_params, DOMAIN, _params_file(tmp_path, **old))
    harness = make_harness(DOMAIN)
    get_client = harness.node.create_client(GetParameters, "/maskmvs_node/get_parameters")
    harness.wait_for_node(node)
    got = _call(harness, get_client, GetParameters.Request(names=["max_age_s", "pose_wait_s"])).values
    assert [got[0].double_value, got[1].double_value] == [15.0, 0.3]
    assert node.stop() == 0
    warned = [line for line in node.stderr.splitlines() if "[WARN]" in line and "is deprecated" in line]
    assert len(warned) == 2 and "use max_age_s" in warned[0] + warned[1] and "use pose_wait_s" in "".join(warned), (
        node.stderr
    )


def test_large_images_profile_is_the_shipped_fast_dds_file():
    """The path the slow-transport warning names is a Fast DDS profile with the 32 MB shared-memory segment."""
    path = large_images_profile()
    assert path.read_text() == (REPO / "config" / "fastdds_large_images.xml").read_text()
    assert "<segment_size>33554432</segment_size>" in path.read_text()
