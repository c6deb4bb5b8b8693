"""Parameters that carry a unit say it; the old names still work, with a warning that names the new one."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import pytest
import yaml

from maskmvs_ros.cli.main import main
from maskmvs_ros.errors import ConfigError, DeprecatedParameterWarning
from maskmvs_ros.stream.params import PARAMS, PARAMS_BY_NAME, RENAMED, load_params_file, upgrade_names, validate_params

REPO = Path(__file__).resolve().parents[2]
UNIT = re.compile(r"_(s|m|m_s|deg|deg_s)$")


def test_every_new_name_is_a_parameter_with_its_unit_and_no_old_name_is() -> None:
    for old, new in RENAMED.items():
        assert new in PARAMS_BY_NAME and old not in PARAMS_BY_NAME, (old, new)
        assert UNIT.search(new), new


def test_the_shipped_params_file_uses_the_new_names_only() -> None:
    names = set(yaml.safe_load((REPO / "config" / "maskmvs.yaml").read_text())["/**"]["ros__parameters"])
    assert names == {p.name for p in PARAMS}
    assert not names & set(RENAMED)


def test_an_old_name_applies_to_the_new_one_with_a_warning_naming_it() -> None:
    with pytest.warns(DeprecatedParameterWarning) as record:
        params = validate_params({"min_baseline": 0.05, "max_gap": 2.0})
    assert [str(w.message).split(";")[:2] for w in record] == [
        ["parameter min_baseline is deprecated", " use min_baseline_m (same value and unit"],
        ["parameter max_gap is deprecated", " use max_gap_s (same value and unit"],
    ]
    assert params.min_baseline_m == 0.05 and params.max_gap_s == 2.0
    assert params.keyframe_config().min_baseline == 0.05 and params.keyframe_config().max_gap_s == 2.0
    with pytest.warns(DeprecatedParameterWarning, match="pose_wait_s"):
        assert params.replace(pose_wait=0.25).pose_wait_s == 0.25
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new names do not warn
        assert validate_params({"min_baseline_m": 0.05}).min_baseline_m == 0.05


def test_an_old_and_a_new_name_together_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"parameter max_age: the old name of max_age_s, which is given too"):
        upgrade_names({"max_age": 10.0, "max_age_s": 12.0})


def test_an_old_name_in_a_params_file(tmp_path: Path) -> None:
    path = tmp_path / "old.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"plane_min_depth": 0.2, "diagnostics_period": 2.0}}}))
    with pytest.warns(DeprecatedParameterWarning) as record:
        params = load_params_file(path)
    assert params.plane_min_depth_m == 0.2 and params.diagnostics_period_s == 2.0
    assert sorted(str(w.message).split()[1] for w in record) == ["diagnostics_period", "plane_min_depth"]


def test_an_old_name_in_set_prints_one_warning_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--set`` takes the old name; the warning is one line on stderr, before the (here) missing input fails."""
    rc = main(["replay", str(tmp_path / "missing"), "--out", str(tmp_path / "out"), "--set", "max_baseline=0.4"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "maskmvs: warning: --set max_baseline: deprecated; use max_baseline_m" in err.splitlines()[0], err
