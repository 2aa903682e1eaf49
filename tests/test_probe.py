"""Probes: they read what an embedding holds, and only ever score on held-out episodes."""

import json

import numpy as np
import pytest

from dynamo import DynamoError
from dynamo.cli import main
from dynamo.eval.probes import (format_probe, heldout_spread, linear_probe, probe_embeddings, r2_score, ridge_fit,
                                 ridge_predict)


def test_ridge_and_r2_by_hand():
    X = np.array([[0.0], [1.0], [2.0], [3.0]])
    Y = 2 * X + 1
    W = ridge_fit(X, Y, alpha=0.0)
    np.testing.assert_allclose(W.ravel(), [2.0, 1.0], atol=1e-9)
    assert r2_score(Y, ridge_predict(X, W))[0] == pytest.approx(1.0)
    assert r2_score(Y, np.full_like(Y, Y.mean()))[0] == pytest.approx(0.0)


def test_state_embedding_reads_perfectly_and_noise_reads_nothing(toy_store):
    state = toy_store.array("state")
    rng = np.random.default_rng(0)
    good = probe_embeddings(np.concatenate([state, 0.01 * rng.normal(size=(len(state), 8))], 1).astype(np.float32), toy_store, k=5)
    assert min(good["linear_r2"][:6]) > 0.98
    # Fig. 2 as a number: an embedding that holds only the block finds neighbours with the block, not the arm
    block_only = probe_embeddings(np.concatenate([state[:, 2:4], 0.001 * rng.normal(size=(len(state), 2))], 1)
                                  .astype(np.float32), toy_store, k=5)
    ratio = np.array(block_only["knn_error"]) / np.array(block_only["knn_error_random"])
    assert ratio[2] < 0.3 and ratio[3] < 0.3 and ratio[6] > 0.7 and ratio[7] > 0.7
    noise = probe_embeddings(rng.normal(size=(len(state), 16)).astype(np.float32), toy_store, k=5)
    assert max(noise["linear_r2"]) < 0.2
    assert all(0.7 < a / b < 1.3 for a, b in zip(noise["knn_error"], noise["knn_error_random"]))


def test_a_memorising_embedding_scores_nothing_on_held_out_episodes(toy_store):
    """Each frame gets a random code; the probe could fit the training frames perfectly (more dims than frames),
    so a probe scored on its own training data would report R^2 ~ 1. Held out, it must report ~0 or less."""
    n = toy_store.n_steps
    codes = np.random.default_rng(1).normal(size=(n, n + 10)).astype(np.float32)
    r = probe_embeddings(codes, toy_store, k=5)
    assert r["linear_r2_mean"] < 0.2
    assert r["n_test_frames"] > 0 and r["n_train_frames"] + r["n_test_frames"] == n


def test_probe_errors_and_cli_json(toy_store, tmp_path, capsys):
    with pytest.raises(DynamoError, match="rows"):
        probe_embeddings(np.zeros((3, 4), np.float32), toy_store)
    with pytest.raises(DynamoError, match="NaN"):
        probe_embeddings(np.full((toy_store.n_steps, 4), np.nan, np.float32), toy_store)
    assert main(["probe", "--encoder", "random", "--data", str(toy_store.path), "--k", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("linear_r2", "linear_r2_mean", "knn_error", "knn_error_random", "nn_action_mse"):
        assert key in out
    assert len(out["linear_r2"]) == 8 and out["state_names"][2] == "block_x"
    assert main(["probe", "--encoder", str(tmp_path / "nope"), "--data", str(toy_store.path)]) == 2


def test_a_dimension_that_barely_moves_in_the_held_out_episodes_is_flagged():
    """A knob at rest in every held-out frame: its R^2 divides by almost nothing, so the table says so."""
    Ytr = np.array([[0.0, 0.0], [2.0, 1.0], [0.0, 2.0], [2.0, 3.0]])     # training means 1.0, 1.5; stds 1.0, ~1.118
    Yte = np.array([[1.0, 0.0], [1.02, 3.0], [0.98, 1.5]])             # col 0 sits at the training mean
    sp = heldout_spread(Ytr, Yte)
    np.testing.assert_allclose(sp, [np.sqrt(0.0008 / 3) / 1.0, np.sqrt(4.5 / 3) / np.sqrt(1.25)], rtol=1e-9)
    r = {"linear_r2": [-3.0, 0.8], "linear_r2_mean": -1.1, "knn_error": [0.1, 0.2], "knn_error_random": [0.2, 0.4],
         "heldout_spread": sp.tolist(), "linear_rmse_over_std": (2.0 * sp[0], 0.5 * sp[1]), "n_train_frames": 4, "n_test_frames": 3, "state_names": ["knob", "arm"]}
    knob, arm = format_probe(r).splitlines()[1:3]
    assert "not meaningful" in knob and "not meaningful" not in arm
    assert f"RMS error {2.0 * sp[0]:.2f}" in knob                      # sqrt(1 - (-3)) x the spread


def test_probe_reports_the_held_out_spread(toy_store):
    state = toy_store.array("state")
    r = probe_embeddings(state.astype(np.float32), toy_store, k=5)
    assert len(r["heldout_spread"]) == state.shape[1] and min(r["heldout_spread"]) > 0
    assert r["low_spread_dims"] == [i for i, s in enumerate(r["heldout_spread"]) if s < 0.3]
    # the RMS error in training stds, by hand from the held-out frames
    tr, te = np.setdiff1d(np.arange(toy_store.n_episodes), r["test_episodes"]), np.array(r["test_episodes"])
    y_te = np.concatenate([state[sum(toy_store.episode_lengths[:e]):sum(toy_store.episode_lengths[:e + 1])] for e in te])
    y_tr = np.concatenate([state[sum(toy_store.episode_lengths[:e]):sum(toy_store.episode_lengths[:e + 1])] for e in tr])
    sp = np.sqrt(((y_te - y_tr.mean(0)) ** 2).mean(0)) / y_tr.std(0)
    np.testing.assert_allclose(r["heldout_spread"], sp, rtol=1e-5)
    assert max(r["linear_rmse_over_std"]) < 0.05                     # the state reads itself: no error


def test_a_feature_nearly_off_in_training_does_not_wreck_held_out_frames():
    """A ReLU unit that is almost never on: 1e-5 of noise in training, 0.05 in some held-out frames. Scaled by its
    own std it would weigh a thousand times a live unit there; left out as nearly constant, the probe reads the
    target as it does without that unit."""
    rng = np.random.default_rng(0)
    n_tr, n_te = 2000, 400
    y = rng.normal(size=(n_tr + n_te, 1))
    live = np.concatenate([y + 0.3 * rng.normal(size=y.shape), rng.normal(size=(len(y), 7))], axis=1)
    dead = np.abs(rng.normal(size=(len(y), 1))) * 1e-5
    dead[n_tr::4] = 0.05                                                 # turned on in a quarter of held-out frames
    ep = np.repeat(np.arange(20), n_tr // 20)
    X = np.concatenate([live, dead], axis=1)
    without = linear_probe(live[:n_tr], y[:n_tr], live[n_tr:], y[n_tr:], ep_tr=ep)
    with_dead = linear_probe(X[:n_tr], y[:n_tr], X[n_tr:], y[n_tr:], ep_tr=ep)
    assert without[0] > 0.85
    np.testing.assert_allclose(with_dead, without, atol=0.02)
