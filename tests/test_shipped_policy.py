"""The policy shipped in furuta_gym/shipped works out of the box: evaluate and export."""

import json

import pytest

from furuta_gym import evaluate
from furuta_gym.export import export_onnx
from furuta_gym.policies import shipped_policy


def test_shipped_policy_has_its_report():
    path = shipped_policy()
    report = json.loads((path.parent / "results.json").read_text())
    assert report["summary"]["nominal"]["success_rate"] == 1.0
    assert (path.parent / "report.md").is_file() and (path.parent / "config.yaml").is_file()


def test_evaluate_shipped_policy_swings_up_the_nominal_rig(tmp_path):
    report = evaluate.main(["shipped", "--episodes", "0", "--nominal-episodes", "2", "--out", str(tmp_path), "--no-video"])
    nominal = report["summary"]["nominal"]
    assert nominal["success_rate"] == 1.0 and nominal["time_to_upright_median_s"] < 8.0
    assert (tmp_path / "report.md").is_file()


def test_export_shipped_policy_to_onnx(tmp_path):
    report = export_onnx(shipped_policy(), tmp_path / "policy.onnx", units="volts")
    assert report["max_abs_diff"] <= 1e-5 * 10.0


def test_unknown_shipped_policy():
    with pytest.raises(ValueError, match="no shipped policy"):
        shipped_policy("nope")
