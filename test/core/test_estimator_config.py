"""Typed configs: validation errors name the key and the value; from_dict rejects unknown keys."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from maskmvs_ros.core.estimator_config import (
    EstimatorConfig,
    Method,
    ModelConfig,
    PhotoCost,
    from_dict,
    load_yaml,
    resolve_planes,
)
from maskmvs_ros.core.planes import PAPER_HIST16_M
from maskmvs_ros.errors import ConfigError, MaskMVSError


class TestEstimatorConfig:
    def test_defaults_are_valid(self) -> None:
        cfg = from_dict(EstimatorConfig, {})
        assert cfg.method is Method.MASKMVS and cfg.cost is PhotoCost.ZNCC

    def test_strings_become_enums(self) -> None:
        cfg = from_dict(EstimatorConfig, {"method": "planesweep", "cost": "sad", "window": 5})
        assert cfg.method is Method.PLANESWEEP and cfg.cost is PhotoCost.SAD

    @pytest.mark.parametrize(
        ("key", "value", "expected"),
        [
            ("method", "colmap", "method: expected one of maskmvs, planesweep, got 'colmap'"),
            ("cost", "ssd", "cost: expected one of zncc, sad, got 'ssd'"),
            ("height", 8, "height: must be 0 (default) or an integer in [16, 4096] px, got 8"),
            ("width", 320.5, "width: must be 0 (default) or an integer in [16, 4096] px, got 320.5"),
            ("window", 4, "window: must be an odd integer in [1, 31] px, got 4"),
            ("window", 33, "got 33"),
            ("threads", -1, "threads: must be an integer >= 0, got -1"),
            ("num_planes", 1, "num_planes: must be an integer in [2, 256], got 1"),
            ("plane_min_depth_m", 20.0, "plane_min_depth_m < plane_max_depth_m, got 20.0, 10.0"),
            ("plane_min_depth_m", "near", "plane_min_depth_m: must be a finite number, got 'near'"),
            ("plane_max_depth_m", float("nan"), "plane_max_depth_m: must be a finite number, got nan"),
            ("planes", 16, "planes: expected a string, got 16"),
            (
                "planes",
                "uniform",
                "planes: expected one of auto, inverse, log, adaptive, paper or a planes .yaml path, got 'uniform'",
            ),
            ("device", None, "device: expected a string, got None"),
            ("test_time_flip", "yes", "test_time_flip: expected true or false, got 'yes'"),
            ("compile", 1, "compile: expected true or false, got 1"),
        ],
    )
    def test_bad_value_names_key_and_value(self, key: str, value: object, expected: str) -> None:
        with pytest.raises(ConfigError) as info:
            from_dict(EstimatorConfig, {key: value})
        assert expected in str(info.value)
        assert isinstance(info.value, MaskMVSError)

    def test_unknown_key(self) -> None:
        with pytest.raises(ConfigError, match=r"^estimator\.windw: unknown key \(known: .*window"):
            from_dict(EstimatorConfig, {"window": 7, "windw": 9}, "estimator")


class TestModelConfig:
    def test_defaults_are_the_paper_planes(self) -> None:
        cfg = ModelConfig().validate()
        assert cfg.num_planes == 16
        assert cfg.planes_m == list(PAPER_HIST16_M)

    def test_planes_become_a_float_list(self) -> None:
        cfg = ModelConfig(planes_m=np.array([1, 2, 4])).validate()
        assert cfg.planes_m == [1.0, 2.0, 4.0] and all(type(x) is float for x in cfg.planes_m)

    @pytest.mark.parametrize(
        ("key", "value", "expected"),
        [
            ("planes_m", [1.0, 0.5], "model.planes_m: plane depths must be strictly increasing, got [1.0, 0.5]"),
            ("planes_m", [2.0], "model.planes_m: need at least 2 plane depths, got [2.0]"),
            ("planes_m", ["a", "b"], "model.planes_m: expected a list of plane depths in m, got ['a', 'b']"),
            ("planes_m", "1 2 3", "model.planes_m: expected a list of depths in m, got '1 2 3'"),
            ("masknet_width", 0.0, "model.masknet_width: must be in (0, 4], got 0.0"),
            ("dispnet_width", 5, "model.dispnet_width: must be in (0, 4], got 5"),
            ("dispnet_width", "wide", "model.dispnet_width: must be a finite number, got 'wide'"),
            ("height", 8, "model.height: must be an integer in [16, 4096] px, got 8"),
            ("width", "320", "model.width: must be an integer in [16, 4096] px, got '320'"),
            ("normalisation", "imagenet", "model.normalisation: only 'per_image' is supported, got 'imagenet'"),
            ("min_depth_m", 200.0, "got 200.0, 100.0"),
            ("max_depth_m", None, "model.max_depth_m: must be a finite number, got None"),
        ],
    )
    def test_bad_value_names_key_and_value(self, key: str, value: object, expected: str) -> None:
        with pytest.raises(ConfigError) as info:
            from_dict(ModelConfig, {key: value}, "model")
        assert expected in str(info.value)

    def test_unknown_key(self) -> None:
        with pytest.raises(ConfigError, match=r"^model\.depth: unknown key"):
            from_dict(ModelConfig, {"depth": 3}, "model")


class TestYamlAndPlanes:
    def test_load_yaml(self, tmp_path: Path) -> None:
        p = tmp_path / "c.yaml"
        p.write_text("method: planesweep\nwindow: 9\n")
        cfg = from_dict(EstimatorConfig, load_yaml(p))
        assert cfg.method is Method.PLANESWEEP and cfg.window == 9
        (tmp_path / "empty.yaml").write_text("")
        assert load_yaml(tmp_path / "empty.yaml") == {}

    @pytest.mark.parametrize(
        ("text", "match"),
        [("- a\n- b\n", "expected a mapping at the top level, got list"), ("a: [1,\n", "not valid YAML")],
    )
    def test_bad_yaml(self, tmp_path: Path, text: str, match: str) -> None:
        p = tmp_path / "bad.yaml"
        p.write_text(text)
        with pytest.raises(ConfigError, match=match):
            load_yaml(p)

    def test_yaml_never_builds_python_objects(self, tmp_path: Path) -> None:
        p = tmp_path / "evil.yaml"
        p.write_text("method: !!python/object/apply:os.system ['true']\n")
        with pytest.raises(ConfigError, match="not valid YAML"):
            load_yaml(p)

    def test_missing_yaml(self, tmp_path: Path) -> None:
        with pytest.raises(ConfigError, match="cannot read"):
            load_yaml(tmp_path / "missing.yaml")

    def test_resolve_planes(self, repo_root: Path) -> None:
        inv = resolve_planes("inverse", 0.5, 10.0, 4)
        np.testing.assert_allclose(1.0 / inv, [2.0, 2.0 - 1.9 / 3, 2.0 - 3.8 / 3, 0.1])  # nearest first
        np.testing.assert_allclose(
            resolve_planes("log", 0.5, 10.0, 4), [0.5, 0.5 * 20 ** (1 / 3), 0.5 * 20 ** (2 / 3), 10.0]
        )
        np.testing.assert_array_equal(resolve_planes("paper", 0.5, 10.0, 4), PAPER_HIST16_M)
        from_file = resolve_planes(str(repo_root / "config" / "planes" / "paper_hist16.yaml"), 0.5, 10.0, 4)
        np.testing.assert_array_equal(from_file, PAPER_HIST16_M)
        with pytest.raises(
            ConfigError, match="planes: expected 'inverse', 'log', 'paper' or a .yaml path, got 'histogram'"
        ):
            resolve_planes("histogram", 0.5, 10.0, 4)
