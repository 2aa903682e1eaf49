"""Pictures of the long jobs: each file is opened as an image (size, not blank, dynamo's mark), written atomically,
and a file of the same name that dynamo did not write is refused, never replaced."""

import base64
import io
import json
import re

import numpy as np
import pytest
from PIL import Image

from dynamo import DynamoError
from dynamo.cli import main
from dynamo.eval import plots

TINY_SETS = ["--arch", "small_cnn", "--set", 'arch_kwargs={"embed_dim": 16, "width": 8}', "--set", "n_layer=1",
             "--set", "n_head=2", "--set", "n_embd=8", "--set", "batch_size=8", "--set", "log_every=1"]


def open_png(path_or_bytes, min_size=(200, 100)) -> Image.Image:
    """The picture, checked: a PNG at least ``min_size``, not one flat colour, marked as dynamo's."""
    src = io.BytesIO(path_or_bytes) if isinstance(path_or_bytes, bytes) else path_or_bytes
    im = Image.open(src)
    im.load()
    assert im.format == "PNG" and im.width >= min_size[0] and im.height >= min_size[1], im.size
    assert np.asarray(im.convert("RGB"), dtype=np.float32).var() > 0, "blank picture"
    assert plots.KEY in im.text
    return im


def foreign_png(path):
    Image.fromarray(np.full((4, 4, 3), 7, np.uint8)).save(path)
    return path.read_bytes()


def pretrain_args(store, run, steps=3):
    return ["pretrain", "--data", str(store.path), "--preset", "pusht", "--steps", str(steps), "--out", str(run),
            "--no-progress", *TINY_SETS]


@pytest.fixture(scope="module")
def tiny_run(toy_store, tmp_path_factory):
    run = tmp_path_factory.mktemp("plots") / "run"
    assert main(pretrain_args(toy_store, run, steps=2)) == 0
    return run


def test_read_log_keeps_the_latest_record_of_each_step_and_skips_a_torn_line(tmp_path):
    log = tmp_path / "log.jsonl"
    log.write_text('{"step": 1, "loss": 3.0}\n{"step": 2, "loss": 2.0}\n{"step": 2, "loss": 1.5}\n{"step": 3, "lo')
    assert plots.read_log(log) == [{"step": 1, "loss": 3.0}, {"step": 2, "loss": 1.5}]
    assert plots.read_log(tmp_path / "none.jsonl") == []


def test_pretrain_draws_the_whole_run_and_redraws_it_on_resume(toy_store, tmp_path, capsys):
    run = tmp_path / "r"
    args = pretrain_args(toy_store, run)
    assert main(args + ["--time-limit", "0"]) == 0                    # stops after step 1 of 3
    first = (run / "curves.png").read_bytes()
    im = open_png(run / "curves.png")
    assert im.width > 2 * im.height and im.text[plots.KEY] == "pretrain curves"
    assert "training curves drawn in" in capsys.readouterr().out
    assert main(args + ["--resume"]) == 0
    assert (run / "curves.png").read_bytes() != first                  # redrawn with every step, before the resume too
    open_png(run / "curves.png")
    assert [r["step"] for r in plots.read_log(run / "log.jsonl")] == [1, 2, 3]
    assert not [p for p in run.iterdir() if ".tmp" in p.name]          # no temporary left beside it
    # a curves.png dynamo did not write is refused before any training, and stays as it was
    theirs = foreign_png(run / "curves.png")
    capsys.readouterr()
    assert main(args + ["--resume"]) == 2
    assert "was not written by dynamo" in capsys.readouterr().err
    assert (run / "curves.png").read_bytes() == theirs
    assert main(args + ["--overwrite"]) == 2                          # nothing of the run is removed for it either
    assert (run / "encoder.safetensors").is_file() and (run / "curves.png").read_bytes() == theirs


def test_probe_plot_draws_r2_bars_beside_a_random_init_of_the_same_architecture(toy_store, tiny_run, tmp_path, capsys):
    png = tmp_path / "probe.png"
    args = ["probe", "--encoder", str(tiny_run), "--data", str(toy_store.path), "--k", "5", "--plot", str(png)]
    assert main(args + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["random_init"]["encoder"] == "random init (small_cnn)"
    assert len(out["random_init"]["linear_r2"]) == len(out["linear_r2"]) == 8
    im = open_png(png, (500, 200))
    assert im.text[plots.KEY] == "probe"
    assert main(args) == 2 and "--overwrite" in capsys.readouterr().err  # its own picture: needs --overwrite
    assert main(args + ["--overwrite"]) == 0
    theirs = foreign_png(png)
    assert main(args + ["--overwrite"]) == 2 and "not written by dynamo probe" in capsys.readouterr().err
    assert png.read_bytes() == theirs


def test_each_verb_replaces_only_its_own_picture(toy_store, tiny_run, tmp_path, capsys):
    """Ownership is per verb: probe --plot RUN/curves.png --overwrite does not replace pretrain's curves (one line,
    exit 2, the file unchanged), and pretrain does not replace a probe's picture named curves.png."""
    curves = tiny_run / "curves.png"
    theirs = curves.read_bytes()
    assert plots.is_own_picture(curves, plots.CURVES_TAG) and not plots.is_own_picture(curves, plots.PROBE_TAG)
    capsys.readouterr()
    assert main(["probe", "--encoder", "random", "--data", str(toy_store.path), "--k", "5", "--plot", str(curves),
                 "--overwrite"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "not written by dynamo probe" in err, err
    assert curves.read_bytes() == theirs
    run = tmp_path / "r"
    run.mkdir()
    (run / "curves.png").write_bytes(plots.probe_png({"x": {"linear_r2": [0.5], "linear_r2_mean": 0.5,
                                                             "knn_error": [1.0], "knn_error_random": [2.0]}}))
    probe_bytes = (run / "curves.png").read_bytes()
    assert main(pretrain_args(toy_store, run, steps=1)) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "is dynamo's probe picture, not a pretrain curves one" in err, err
    assert (run / "curves.png").read_bytes() == probe_bytes
    page = plots.html_report("t", [])
    assert plots.picture_tag(plots.write_picture(tmp_path / "r.html", page, plots.REPORT_TAG)) == plots.REPORT_TAG
    with pytest.raises(DynamoError, match="is dynamo's report picture, not a probe one"):
        plots.write_picture(tmp_path / "r.html", page, plots.PROBE_TAG)


def test_a_failure_drawing_the_curves_does_not_fail_a_finished_pretraining(toy_store, tmp_path, capsys, monkeypatch):
    def broken(records, title=""):
        raise RuntimeError("no fonts\nsecond line")

    monkeypatch.setattr(plots, "curves_png", broken)
    run = tmp_path / "r"
    assert main(pretrain_args(toy_store, run, steps=1) + ["--json"]) == 0
    out, err = capsys.readouterr()
    lines = out.strip().splitlines()
    assert lines[-2].startswith(f"encoder written to {run}/encoder.safetensors") and json.loads(lines[-1])["finished"]
    assert err.strip() == f"pretrain: warning: {run / 'curves.png'} not drawn (no fonts)"
    assert (run / "encoder.safetensors").is_file() and not (run / "curves.png").exists()


def test_probe_plot_of_random_init_draws_one_encoder(toy_store, tmp_path, capsys):
    png = tmp_path / "p" / "random.png"
    assert main(["probe", "--encoder", "random", "--data", str(toy_store.path), "--k", "5", "--plot", str(png),
                 "--json"]) == 0
    assert "random_init" not in json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    open_png(png, (500, 200))


def embedded_pngs(html_path) -> list[bytes]:
    """The base64 PNGs of a self-contained HTML report, decoded."""
    text = html_path.read_text()
    return [base64.b64decode(d) for d in re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", text)]


def test_html_report_embeds_decodable_pictures_and_write_picture_refuses_foreign_files(tmp_path):
    frames = np.random.default_rng(0).integers(0, 255, (12, 1, 16, 16, 3), dtype=np.uint8)
    strip = plots.frame_strip_png(frames, "a rollout")
    bars = plots.success_png({"dynamo": {"success_rate": 0.5, "episodes": 4},
                              "random": {"success_rate": 0.25, "episodes": 4}}, "toy")
    page = plots.html_report("report <test>", [("frames", strip, "caption & more"), ("bars", bars, "")], "| a | b |")
    path = plots.write_picture(tmp_path / "report.html", page, plots.REPORT_TAG)
    assert plots.is_own_picture(path, plots.REPORT_TAG)
    text = path.read_text()
    assert "report &lt;test&gt;" in text and "<pre>| a | b |</pre>" in text
    decoded = embedded_pngs(path)
    assert decoded == [strip, bars]
    for d in decoded:
        open_png(d)
    stacked = open_png(plots.stack_png(decoded))
    assert stacked.height == sum(Image.open(io.BytesIO(d)).height for d in decoded) + 10
    (tmp_path / "mine.html").write_text("<html>my notes</html>")
    with pytest.raises(DynamoError, match="not written by dynamo"):
        plots.write_picture(tmp_path / "mine.html", page, plots.REPORT_TAG)
    assert (tmp_path / "mine.html").read_text() == "<html>my notes</html>"


def test_quickstart_refuses_a_report_it_did_not_write_before_any_work(tmp_path, capsys):
    from dynamo.outputs import mark

    q = tmp_path / "q"
    q.mkdir()
    mark(q, "quickstart")                                              # an earlier quickstart's folder ...
    (q / "report.html").write_text("<p>my own report</p>")              # ... holding the user's report.html
    assert main(["quickstart", "--out", str(q), "--episodes", "2", "--image-size", "16", "--steps", "1",
                 "--no-policy"]) == 2
    assert "was not written by dynamo" in capsys.readouterr().err
    assert (q / "report.html").read_text() == "<p>my own report</p>" and not (q / "data").exists()
