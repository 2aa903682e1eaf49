"""benchmarks/rollout_drift.py: where a policy's rollouts leave its demos, measured in the env's state for a policy
on pixels as for one on the state (the same demos, the same units)."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from dynamo.cli import main

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "rollout_drift.py"


def _drift():
    spec = importlib.util.spec_from_file_location("rollout_drift", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.main


@pytest.mark.parametrize("encoder", ["state", "random"])
def test_drift_is_measured_in_the_state_for_state_and_pixel_policies(toy_store, tmp_path, encoder, capsys):
    from dynamo.data.store import EpisodeStore
    from dynamo.envs.toy import make_env
    from dynamo.eval.rollout import eval_seed

    pol = tmp_path / f"knn_{encoder}"
    assert main(["train-policy", "--encoder", encoder, "--data", str(toy_store.path), "--policy", "knn", "--set", "k=1",
                 "--env", "toy", "--out", str(pol), "--no-progress"]) == 0
    out = tmp_path / "drift.json"
    assert _drift()([str(pol), str(toy_store.path), "--episodes", "2", "--every", "5", "--json", str(out)]) == 0
    got = json.loads(out.read_text())
    printed = capsys.readouterr().out
    assert got["pixels"] is (encoder != "state")
    assert ("pixels at 32 px" in printed) is (encoder != "state")
    # step 0 is the reset state of eval episode 0 and 1, before the policy acts: its distance by hand
    demo = EpisodeStore(toy_store.path).array("state").astype(np.float64)
    mu, sd = demo.mean(0), demo.std(0) + 1e-6
    env = make_env(image_size=32)
    d0 = []
    for i in range(2):
        s0 = env.reset(seed=eval_seed(0, i))[0]["state"].astype(np.float64)
        d0.append(np.linalg.norm((demo - mu) / sd - (s0 - mu) / sd, axis=1).min())
    assert got["rows"][0]["step"] == 0
    assert got["rows"][0]["distance_median"] == pytest.approx(float(np.median(d0)), rel=1e-5)
    assert got["rows"][0]["distance_max"] == pytest.approx(float(np.max(d0)), rel=1e-5)
    assert len(got["ends"]) == 2 and got["scale"] > 0
