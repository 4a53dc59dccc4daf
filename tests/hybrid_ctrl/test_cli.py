"""The command line, run as a user would (in-process through main())."""
import json

import pytest

from hybrid_ctrl.cli import main


def test_info_json_describes_hand_and_skin(capsys):
    assert main(["info", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [j["name"] for j in data["hand"]["joints"]] == [f"joint_{i}" for i in range(16)]
    assert data["hand"]["joints"][12]["lower"] == pytest.approx(0.263)
    skin = data["skin"]
    assert (skin["layout"], skin["taxels"], skin["values"]) == ("paper-384", 384, 1152)
    assert skin["segments"] == {"DP": 96, "MP": 64, "PP1": 64, "PP2": 48, "palm": 112}
    assert {"paper-384", "xela-368"} <= set(skin["available"])


def test_info_for_the_xela_layout(capsys):
    assert main(["info", "--json", "--layout", "xela-368"]) == 0
    assert json.loads(capsys.readouterr().out)["skin"]["taxels"] == 368


def test_simulate_writes_a_summary_and_a_recording(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["simulate", "--object", "sponge", "--controller", "scripted", "--duration", "3.2",
                 "--out", str(out)])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["object"] == "sponge" and summary["soft"] is True
    assert summary["peak_total_normal_force"] > 0.2  # the pinch touches the sponge by 3 s
    assert summary["compression_peak_mm"] > 0.0
    assert set(summary["final_pose"]) == {"xyz", "quaternion_wxyz", "tilt_deg"}
    assert (out / "recording.html").stat().st_size > 10_000


def test_bad_object_name_is_a_clear_error(capsys):
    assert main(["simulate", "--object", "teapot", "--duration", "0.1", "--out", "/tmp/unused"]) == 2
    err = capsys.readouterr().err
    assert "unknown object 'teapot'" in err and "plastic_tube" in err


def test_evaluate_writes_per_trial_results_and_rates(tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["evaluate", "--controller", "scripted", "--objects", "potato_chip_cylinder", "--trials", "2",
                 "--seed", "4", "--duration", "1.0", "--json", str(out), "--no-progress"]) == 0
    report = json.loads(out.read_text())
    assert report["trials_per_object"] == 2 and len(report["results"]) == 2
    assert [r["trial"] for r in report["results"]] == [0, 1]
    assert report["results"][0]["initial_pose"] != report["results"][1]["initial_pose"]
    row = report["objects"]["potato_chip_cylinder"]
    assert row["success_rate"] == report["success_rate"] == 0.0  # 1 s is too short to lift
    assert {"palm_distance", "orientation_error_deg", "success"} <= set(report["results"][0])
    taxels = [r["peak_taxel_normal_force"] for r in report["results"]]
    assert row["peak_taxel_normal_force_max"] == max(taxels) and report["taxel_limit"] == 3.0
    assert row["trials_over_taxel_limit"] == sum(t > 3.0 for t in taxels)
    assert "taxel max (N)" in capsys.readouterr().out


def test_demo_runs_the_hybrid_and_says_so(tmp_path, capsys):
    """The shipped default: the shipped GCN prior behind the filter, a verdict naming both."""
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "demo: policy controller behind the safety filter, object potato_chip_cylinder" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller"] == "policy" and summary["safety_enabled"] is True
    assert summary["policy_checkpoint"].endswith("gcn-compact.pt")
    assert 0.0 <= summary["safety_clamped_fraction"] <= 1.0 and summary["safety_total_limit"] == 12.0
    verdict = printed.strip().splitlines()[-1]
    assert verdict.startswith("potato_chip_cylinder (light-hard-slippery), "
                              "policy controller behind the safety filter: ")
    assert "against the class limit 12.0 N" in verdict and "% of ticks" in verdict
