"""The main job end to end at a tiny size: collect, pretrain, probe, policies on both encoders, rollouts, report
(tables and pictures)."""

import json
from pathlib import Path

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
    # the pictures: one self-contained page whose embedded PNGs decode, the same stacked in one PNG, the run's curves
    from test_plots import embedded_pngs, open_png

    pictures = [open_png(png) for png in embedded_pngs(out / "report.html")]
    assert [im.text["dynamo"] for im in pictures] == ["success", "probe", "neighbours", "frames", "pretrain curves"]
    stacked = open_png(out / "report.png", (1000, 1000))
    assert stacked.height > sum(im.height for im in pictures)
    open_png(Path(report["settings"]["run"]) / "curves.png")
    # a second call finds every stage done and changes nothing
    before, page = (out / "report.json").read_text(), (out / "report.html").read_bytes()
    assert main(args) == 0
    assert json.loads((out / "report.json").read_text())["policy"] == json.loads(before)["policy"]
    assert (out / "report.html").read_bytes() == page and "report already drawn" in capsys.readouterr().out
