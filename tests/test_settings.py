"""The one settings validator (dynamo.settings) and the CLI's one top-level handler (issue 13)."""

from __future__ import annotations

import errno

import pytest

from dynamo import DynamoError
from dynamo.cli import main
from dynamo.config import PretrainConfig, make_config
from dynamo.policies import make_policy_config as policy_config
from dynamo.settings import check_value, in_range


@pytest.mark.parametrize("overrides, says", [
    ({"lr": "abc"}, 'lr="abc" is not a number; lr takes a number > 0'),                        # type
    ({"z_dim": 2.5}, "z_dim=2.5 is not an integer"),                                            # type
    ({"betas": 3}, "betas=3 is not a list"),                                                    # type
    ({"channels_last": 1}, "channels_last=1 is not true or false"),                             # type
    ({"batch_size": 0}, "batch_size=0 is out of range; batch_size takes an integer >= 1"),      # range
    ({"val_fraction": 1.5}, r"val_fraction=1.5 is out of range; val_fraction takes a number in \[0, 1\)"),
    ({"steps": -1}, "steps=-1 is out of range"),                                                # range
    ({"epochs": float("nan")}, "epochs=NaN is not finite"),                                     # range
    ({"target": "bogus"}, 'target="bogus" is not a known value; target takes one of simsiam, ema'),  # enum
    ({"schedule": "linear"}, "schedule takes one of cosine, constant"),                         # enum
    ({"lrr": 1e-4}, r"unknown pretrain setting lrr \(did you mean lr\?\)"),                     # unknown
])
def test_pretrain_config_rejects_each_kind(overrides, says):
    with pytest.raises(DynamoError, match=says):
        make_config("toy", overrides)


@pytest.mark.parametrize("overrides, says", [
    ({"lr": "abc"}, 'mlp setting lr="abc" is not a number'),                                   # type
    ({"hidden_dim": 2.5}, "hidden_dim=2.5 is not an integer"),                                  # type
    ({"batch_size": 0}, "batch_size=0 is out of range"),                                        # range
    ({"dropout": 1.0}, r"dropout=1.0 is out of range; dropout takes a number in \[0, 1\)"),     # range
    ({"seed": -1}, "seed=-1 is out of range"),                                                  # range
    ({"action_horizon": 99}, r"action_horizon=99 is out of range.*pred_horizon"),              # cross-field range
    ({"hiden_dim": 3}, r"unknown mlp setting hiden_dim \(did you mean hidden_dim\?\)"),         # unknown
])
def test_policy_config_rejects_each_kind(overrides, says):
    with pytest.raises(DynamoError, match=says):
        policy_config("mlp", None, **overrides)


def test_policy_enum():
    with pytest.raises(DynamoError, match="prediction_type takes one of epsilon, sample"):
        policy_config("diffusion", None, prediction_type="v_prediction")


def test_values_are_normalised_but_not_retyped():
    cfg = PretrainConfig.from_dict({"steps": 1e3, "betas": [0.9, 0.95], "epochs": 40})
    assert cfg.steps == 1000 and isinstance(cfg.steps, int)
    assert cfg.betas == (0.9, 0.95)
    assert cfg.epochs == 40 and isinstance(cfg.epochs, int)      # an int stays an int: run hashes do not change
    assert policy_config("knn", None, steps=0).steps == 0         # kNN does not train: 0 steps is fine
    assert check_value("x", None, int | None, ">= 1") is None


def test_ranges():
    assert in_range(0, "[0, 1)") and not in_range(1, "[0, 1)") and in_range(1, "(0, 1]")
    assert in_range(1, ">= 1") and not in_range(1, "> 1") and not in_range(float("nan"), ">= 0")


def _boom(exc):
    def run(args):
        raise exc
    return run


def test_unexpected_error_is_one_line_with_a_hint(monkeypatch, capsys):
    import dynamo.cli.probe as probe

    monkeypatch.setattr(probe, "run", _boom(RuntimeError("boom\nsecond line")))
    assert main(["probe", "--encoder", "random", "--data", "nowhere"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.strip().splitlines() == [
        "dynamo probe: error: unexpected RuntimeError: boom (rerun with --debug for the traceback)"]


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_shows_the_traceback(monkeypatch, capsys, where):
    import dynamo.cli.probe as probe

    monkeypatch.setattr(probe, "run", _boom(RuntimeError("boom")))
    argv = ["probe", "--encoder", "random", "--data", "nowhere"]
    argv = ["--debug", *argv] if where == "before" else [*argv, "--debug"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "RuntimeError: boom" in err
    assert err.strip().splitlines()[-1] == "dynamo probe: error: unexpected RuntimeError (the traceback above)"


@pytest.mark.parametrize("exc, says", [
    (PermissionError(errno.EACCES, "Permission denied", "/data/store/x.embeddings"),
     "/data/store/x.embeddings: permission denied (not writable or readable by this user)"),
    (OSError(errno.EROFS, "Read-only file system", "/mnt/ro/out"), "/mnt/ro/out: read-only file system"),
    (OSError(errno.ENOSPC, "No space left on device"), "no space left on device"),
])
def test_refusals_of_the_os_are_one_line_naming_the_path(monkeypatch, capsys, exc, says):
    import dynamo.cli.probe as probe

    monkeypatch.setattr(probe, "run", _boom(exc))
    assert main(["probe", "--encoder", "random", "--data", "nowhere"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"dynamo probe: error: {says}"]


def test_a_refusal_wrapped_by_a_library_is_found(monkeypatch, capsys):
    """zarr turns a refused write into KeyError('.zgroup'); the OSError that caused it is what the user sees."""
    import dynamo.cli.probe as probe

    def run(args):
        try:
            raise OSError(errno.EROFS, "Read-only file system", "/mnt/ro/store.partial")
        except OSError as e:
            raise KeyError(".zgroup") from e

    monkeypatch.setattr(probe, "run", run)
    assert main(["probe", "--encoder", "random", "--data", "nowhere"]) == 2
    assert capsys.readouterr().err.strip() == "dynamo probe: error: /mnt/ro/store.partial: read-only file system"
