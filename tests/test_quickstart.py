"""The main job end to end at a tiny size: collect, pretrain, probe, policies on both encoders, rollouts, report."""

import json

from dynamo.cli import main


def test_quickstart_tiny_runs_every_stage_and_reports_both_success_rates(tmp_path, capsys):
    out = tmp_path / "qs"
    args = ["quickstart", "--out", str(out), "--episodes", "6", "--image-size", "32", "--steps", "2",
            "--eval-episodes", "2"]
    assert main(args) == 0
    text = capsys.readouterr().out
    report = json.loads((out / "report.json").read_text())
    assert set(report["policy"]) == {"dynamo", "random"}
    for r in report["policy"].values():
        assert r["episodes"] == 2 and 0.0 <= r["success_rate"] <= 1.0
    assert "dynamo embeddings" in text and "random embeddings" in text          # side by side, printed
    assert (out / "report.md").read_text().count("embeddings |") == 2
    assert list((out / "videos").glob("*.mp4"))
    # a second call finds every stage done and changes nothing
    before = (out / "report.json").read_text()
    assert main(args) == 0
    assert json.loads((out / "report.json").read_text())["policy"] == json.loads(before)["policy"]
