"""Settings and flags: one validator for every setting (dynamo.settings), garbage resume files, truncated weights,
non-finite policy losses. Each case fails before any data is encoded or any training starts (or, for the NaN loss,
at the first bad step), with one line naming the field, file or problem."""

from bad_input import Case

# a tiny pretraining on the case's toy store: small_cnn and a 1-layer transformer, so a real run takes seconds
PRETRAIN = ["pretrain", "--data", "{w}/toy", "--preset", "toy", "--arch", "small_cnn", "--out", "{w}/pr",
            "--set", 'arch_kwargs={"embed_dim": 8, "width": 8}', "--set", "n_layer=1", "--set", "n_head=2",
            "--set", "n_embd=8", "--set", "batch_size=4", "--no-progress"]
TRAIN = ["train-policy", "--encoder", "state", "--data", "{w}/toy", "--policy", "mlp", "--env", "toy",
         "--out", "{w}/p2", "--no-progress"]
REPRO = ["reproduce", "--table", "5", "--out", "{w}/rep", "--dry-run"]
EVAL = ["eval", "--policy", "{w}/pol", "--env", "toy", "--episodes", "1", "--no-progress"]
OFFLINE = ["eval-offline", "--policy", "{w}/pol", "--data", "{w}/toy", "--no-plots", "--no-progress"]
PROBE = ["probe", "--encoder", "{w}/run", "--data", "{w}/toy"]
COLLECT = ["collect", "toy", "--image-size", "16", "--out", "{w}/c", "--no-progress"]


def _nothing_in(*names):
    def after(w):
        for n in names:
            assert not (w / n).exists(), f"{n} was written"
    return after


def _run(w):
    """A finished 2-step run in w/pr (checkpoints at steps 1 and 2)."""
    from dynamo.cli import main

    argv = [a.replace("{w}", str(w)) for a in PRETRAIN]
    assert main(argv + ["--steps", "2", "--set", "ckpt_every=1"]) == 0


def _run_with(path, text):
    def setup(w):
        _run(w)
        (w / "pr" / path).write_text(text)
    return setup


def _truncate(rel):
    def setup(w):
        p = w / rel
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 2])
    return setup


def _write(rel, text):
    def setup(w):
        (w / rel).write_text(text)
    return setup


def _policy_json_setting(w):
    import json

    p = w / "pol" / "policy.json"
    d = json.loads(p.read_text())
    d["config"]["k"] = "five"
    p.write_text(json.dumps(d))


CASES = [
    # ---- pretrain: types, ranges, enums, unknown keys (all before the store is read)
    Case("pretrain-set-lr-not-a-number", PRETRAIN + ["--set", "lr=abc"], says="lr=\"abc\" is not a number",
         after=_nothing_in("pr")),
    Case("pretrain-set-z-dim-float", PRETRAIN + ["--set", "z_dim=2.5"], says="z_dim=2.5 is not an integer"),
    Case("pretrain-set-betas-scalar", PRETRAIN + ["--set", "betas=3"], says="betas=3 is not a list"),
    Case("pretrain-set-betas-out-of-range", PRETRAIN + ["--set", "betas=[0.9, 1.5]"], says="betas"),
    Case("pretrain-lr-negative", PRETRAIN + ["--lr", "-1"], says="lr=-1.0 is out of range"),
    Case("pretrain-batch-size-0", PRETRAIN + ["--batch-size", "0"], says="--batch-size=0 is out of range"),
    Case("pretrain-steps-0", PRETRAIN + ["--steps", "0"], says="steps=0 is out of range", after=_nothing_in("pr")),
    Case("pretrain-steps-negative", PRETRAIN + ["--steps", "-5"], says="steps=-5"),
    Case("pretrain-epochs-0", PRETRAIN + ["--epochs", "0"], says="--epochs=0.0 is out of range"),
    Case("pretrain-seed-negative", PRETRAIN + ["--set", "seed=-1"], says="seed=-1 is out of range"),
    Case("pretrain-target-bogus", PRETRAIN + ["--set", "target=bogus"], says="target takes one of simsiam, ema"),
    Case("pretrain-cov-norm-bogus", PRETRAIN + ["--set", "cov_norm=l2"], says="cov_norm"),
    Case("pretrain-bf16-bogus", PRETRAIN + ["--set", "bf16=maybe"], says="bf16 takes one of auto, on, off"),
    Case("pretrain-val-fraction-1.5", PRETRAIN + ["--set", "val_fraction=1.5"], says="val_fraction=1.5"),
    Case("pretrain-fd-dropout-1", PRETRAIN + ["--set", "fd_dropout=1"], says="fd_dropout"),
    Case("pretrain-unknown-set-key", PRETRAIN + ["--set", "lrr=0.1"],
         says="unknown pretrain setting lrr (did you mean lr?)"),
    Case("pretrain-set-without-equals", PRETRAIN + ["--set", "lr"], says="KEY=VALUE"),
    Case("pretrain-n-head-does-not-divide", PRETRAIN + ["--set", "n_head=3"], says="n_head=3"),
    Case("pretrain-arch-bogus", PRETRAIN + ["--arch", "resnet5"], says="arch"),
    Case("pretrain-device-nonsense", PRETRAIN + ["--device", "nonsense"], says="--device nonsense"),
    Case("pretrain-method-kwargs-unknown", PRETRAIN + ["--method", "byol", "--steps", "1",
                                                       "--set", 'method_kwargs={"nope": 1}'], says="nope"),
    Case("pretrain-time-limit-negative", PRETRAIN + ["--time-limit", "-1"], says="--time-limit"),
    # ---- pretrain --resume: garbage checkpoint pointer or run config, named, nothing rewritten
    Case("pretrain-resume-garbage-latest", PRETRAIN + ["--steps", "2", "--set", "ckpt_every=1", "--resume"],
         setup=_run_with("ckpt/LATEST", "garbage\x00"), says="LATEST"),
    Case("pretrain-resume-latest-not-a-pointer", PRETRAIN + ["--steps", "2", "--set", "ckpt_every=1", "--resume"],
         setup=_run_with("ckpt/LATEST", '{"step": "two", "dir": "../../toy"}'), says="LATEST"),
    Case("pretrain-resume-latest-points-nowhere", PRETRAIN + ["--steps", "2", "--set", "ckpt_every=1", "--resume"],
         setup=_run_with("ckpt/LATEST", '{"step": 1, "dir": "step-0000099"}'), says="step-0000099"),
    Case("pretrain-resume-garbage-config-json", PRETRAIN + ["--steps", "2", "--set", "ckpt_every=1", "--resume"],
         setup=_run_with("config.json", "{not json"), says="config.json"),
    Case("pretrain-resume-config-json-not-an-object", PRETRAIN + ["--steps", "2", "--set", "ckpt_every=1", "--resume"],
         setup=_run_with("config.json", "[1, 2, 3]"), says="config.json"),
    Case("pretrain-init-truncated-weights",
         PRETRAIN + ["--steps", "1", "--init", "imagenet:{w}/run/encoder.safetensors"],
         setup=_truncate("run/encoder.safetensors"), says="encoder.safetensors"),
    # ---- train-policy: flags and --set, checked before the store is encoded
    Case("train-policy-batch-size-0", TRAIN + ["--batch-size", "0"], says="--batch-size=0 is out of range",
         after=_nothing_in("p2")),
    Case("train-policy-steps-0", TRAIN + ["--steps", "0"], says="steps=0 is out of range"),
    Case("train-policy-steps-negative", TRAIN + ["--steps", "-3"], says="steps=-3"),
    Case("train-policy-epochs-0", TRAIN + ["--epochs", "0"], says="--epochs=0"),
    Case("train-policy-lr-negative", TRAIN + ["--lr", "-0.1"], says="lr=-0.1 is out of range"),
    Case("train-policy-seed-negative", TRAIN + ["--seed", "-1"], says="--seed=-1"),
    Case("train-policy-set-lr-not-a-number", TRAIN + ["--set", "lr=abc"], says="lr=\"abc\""),
    Case("train-policy-set-unknown-key", TRAIN + ["--set", "hiden_dim=3"], says="did you mean hidden_dim"),
    Case("train-policy-set-key-of-another-policy", TRAIN + ["--set", "k=3"], says="unknown mlp setting k"),
    Case("train-policy-set-bool-not-a-bool", TRAIN + ["--set", "goal_conditioned=7"], says="goal_conditioned=7"),
    Case("train-policy-dropout-1", TRAIN + ["--set", "dropout=1"], says="dropout=1 is out of range"),
    Case("train-policy-action-horizon-past-prediction", TRAIN + ["--set", "action_horizon=99"],
         says="action_horizon=99"),
    Case("train-policy-proprio-negative", TRAIN + ["--proprio", "-2"], says="--proprio"),
    Case("train-policy-knn-k-0", TRAIN[:6] + ["knn"] + TRAIN[7:] + ["--set", "k=0"], says="k=0"),
    Case("train-policy-diffusion-prediction-type-bogus",
         TRAIN[:6] + ["diffusion"] + TRAIN[7:] + ["--set", "prediction_type=v"], says="prediction_type"),
    Case("train-policy-device-nonsense", TRAIN + ["--device", "gpu7"], says="--device gpu7"),
    Case("train-policy-diverging-lr-nan-loss", TRAIN + ["--steps", "40", "--lr", "1e30", "--set", "grad_clip=0"],
         says="training loss is nan", after=_nothing_in("p2")),
    Case("train-policy-truncated-encoder", TRAIN[:2] + ["{w}/run"] + TRAIN[3:] + ["--steps", "1"],
         setup=_truncate("run/encoder.safetensors"), says="encoder.safetensors"),
    # ---- reproduce: --seeds and the budget's --set, before anything is written
    Case("reproduce-seeds-0", REPRO + ["--seeds", "0"], says="--seeds=0", after=_nothing_in("rep")),
    Case("reproduce-seeds-negative", REPRO + ["--seeds", "-2"], says="--seeds=-2"),
    Case("reproduce-set-unknown-key", REPRO + ["--set", "pretrain_imgs=100"], says="pretrain_imgs",
         after=_nothing_in("rep")),
    Case("reproduce-set-not-a-number", REPRO + ["--set", "pretrain_images=lots"], says="pretrain_images=\"lots\""),
    Case("reproduce-set-unknown-env", REPRO + ["--set", "image_size.mars=64"], says="image_size.mars"),
    Case("reproduce-set-policy-steps-0", REPRO + ["--set", "policy_overrides.mlp.steps=0"],
         says="policy_overrides.mlp.steps=0"),
    Case("reproduce-set-pretrain-enum", REPRO + ["--set", "pretrain_overrides.target=bogus"],
         says="pretrain_overrides.target"),
    Case("reproduce-set-unknown-policy-field", REPRO + ["--set", "policy_overrides.mlp.stepz=5"],
         says="policy_overrides.mlp.stepz"),
    Case("reproduce-set-eval-workers-0", REPRO + ["--set", "eval_workers=0"], says="eval_workers=0"),
    # ---- probe
    Case("probe-k-0", PROBE + ["--k", "0"], says="--k=0"),
    Case("probe-val-fraction-1.5", PROBE + ["--val-fraction", "1.5"], says="--val-fraction=1.5"),
    Case("probe-device-nonsense", PROBE + ["--device", "nonsense"], says="--device nonsense"),
    Case("probe-truncated-encoder", PROBE, setup=_truncate("run/encoder.safetensors"), says="encoder.safetensors"),
    Case("probe-encoder-json-garbage", PROBE, setup=_write("run/encoder.json", "{oops"), says="encoder.json"),
    Case("probe-encoder-json-not-an-object", PROBE, setup=_write("run/encoder.json", "[1]"), says="encoder.json"),
    Case("probe-encoder-json-unknown-arch-kwarg", PROBE,
         setup=_write("run/encoder.json", '{"arch": "small_cnn", "arch_kwargs": {"depth": 3}}'), says="encoder.json"),
    # ---- eval, export, eval-offline: policy folders cut short or edited by hand
    Case("eval-episodes-0", EVAL[:6] + ["0"] + EVAL[7:], says="--episodes=0"),
    Case("eval-workers-0", EVAL + ["--workers", "0"], says="--workers=0"),
    Case("eval-max-steps-0", EVAL + ["--max-steps", "0"], says="--max-steps=0"),
    Case("eval-truncated-policy-weights", EVAL, setup=_truncate("pol/policy.safetensors"), says="policy.safetensors"),
    Case("eval-policy-json-not-an-object", EVAL, setup=_write("pol/policy.json", "[1, 2]"), says="policy.json"),
    Case("eval-policy-json-bad-setting", EVAL, setup=_policy_json_setting, says="k=\"five\""),
    Case("export-truncated-policy-weights", ["export", "{w}/pol", "--out", "{w}/x.pt"],
         setup=_truncate("pol/policy.safetensors"), says="policy.safetensors", after=_nothing_in("x.pt")),
    Case("eval-offline-truncated-policy-weights", OFFLINE, setup=_truncate("pol/policy.safetensors"),
         says="policy.safetensors"),
    Case("eval-offline-holdout-0", OFFLINE + ["--holdout", "0"], says="--holdout=0"),
    Case("eval-offline-device-nonsense", OFFLINE + ["--device", "tpu"], says="--device tpu"),
    # ---- collect
    Case("collect-episodes-0", COLLECT + ["--episodes", "0"], says="--episodes=0", after=_nothing_in("c")),
    Case("collect-workers-0", COLLECT + ["--episodes", "2", "--workers", "0"], says="--workers=0"),
    Case("collect-image-size-0", ["collect", "toy", "--episodes", "2", "--image-size", "0", "--out", "{w}/c"],
         says="--image-size=0"),
    Case("collect-seed-negative", COLLECT + ["--episodes", "2", "--seed", "-4"], says="--seed=-4"),
    Case("quickstart-steps-0", ["quickstart", "--out", "{w}/qs", "--steps", "0"], says="--steps=0",
         after=_nothing_in("qs")),
    Case("quickstart-episodes-negative", ["quickstart", "--out", "{w}/qs", "--episodes", "-1"], says="--episodes=-1"),
    Case("collect-episodes-not-an-integer", COLLECT + ["--episodes", "two"], says="--episodes"),
    # ---- the operating system's refusals: one line naming the path (exit 2)
    Case("export-out-below-a-file", ["export", "{w}/pol", "--out", "{w}/toy/.zattrs/x.pt"], says=".zattrs"),
]
