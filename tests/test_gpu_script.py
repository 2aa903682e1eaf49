"""benchmarks/paper_pusht_gpu.sh --tiny: the paper-scale Push-T path (collect, estimate, pretrain with a time
limit, resume, outputs) end to end on the CPU in seconds."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "paper_pusht_gpu.sh"

pytest.importorskip("gym_pusht")


def _run(*args, timeout=300):
    env = dict(os.environ, PYTHON=sys.executable, OMP_NUM_THREADS=os.environ.get("DYNAMO_TEST_THREADS", "1"))
    return subprocess.run(["bash", str(SCRIPT), *map(str, args)], capture_output=True, text=True, env=env,
                          timeout=timeout)


def test_tiny_run_stops_resumes_and_skips(tmp_path):
    from dynamo.encoders import load_encoder

    out = tmp_path / "out"
    r = _run(out, "--tiny", "--time-limit", "0")                 # stops after the first step
    assert r.returncode == 0, r.stderr[-3000:]
    assert "expected" in r.stdout and "stopped at step 1/" in r.stdout and "Traceback" not in r.stderr
    t = json.loads((out / "timing.json").read_text())
    assert t["finished"] is False and t["step"] == 1 and 0 < t["epochs_done"] < t["epochs"] == 2
    assert not (out / "encoder.safetensors").exists() and (out / "log.jsonl").is_file()
    total = t["total_steps"]

    r = _run(out, "--tiny")                                      # resumes and finishes
    assert r.returncode == 0, r.stderr[-3000:]
    assert "already complete" in r.stdout and "resumed" in r.stdout and "steps left" in r.stdout
    t = json.loads((out / "timing.json").read_text())
    assert t["finished"] is True and t["step"] == total and t["epochs_done"] == 2 and t["device"]
    assert t["images_per_s"] > 0 and t["estimated_images_per_s"] > 0
    assert set(t["wall_seconds"]) == {"collect", "estimate", "pretrain"} and t["stages"]["pretrain"]["runs"] == 2
    assert len((out / "log.jsonl").read_text().splitlines()) == total    # log_every=1 in --tiny
    enc = load_encoder(str(out))
    assert json.loads((out / "encoder.json").read_text())["step"] == total
    with torch.no_grad():
        assert enc(torch.zeros(2, 3, 32, 32, dtype=torch.uint8)).shape == (2, 32)

    before = (out / "encoder.safetensors").read_bytes()
    r = _run(out, "--tiny", "--time-limit", "0")                 # all done: every stage skips
    assert r.returncode == 0, r.stderr[-3000:]
    assert "pretraining already finished" in r.stdout and "finished" in r.stdout.splitlines()[-1]
    assert (out / "encoder.safetensors").read_bytes() == before


def test_bad_arguments_one_line_error(tmp_path):
    for args in [(tmp_path / "o", "--time-limit", "soon"), (tmp_path / "o", "--bogus"), ()]:
        r = _run(*args)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, args
    assert not (tmp_path / "o").exists()
