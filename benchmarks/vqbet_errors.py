"""Where a trained VQ-BeT's action error comes from, on the windows of a store (its training demos, or held-out ones).

    OMP_NUM_THREADS=1 python benchmarks/vqbet_errors.py POLICY_DIR DATA [--episodes 0-99] [--windows 4000]

For the chunk predicted at the last position of each window, the squared error (normalised actions) divided by that
of the constant mean action, for:
- ``recon``: the frozen VQ-VAE's reconstruction from the chunk's own codes (the tokeniser's floor, no prior);
- ``true codes``: the prior's offsets at the true codes (what the offset loss trains; a perfect code head);
- ``argmax``: the prior's argmax codes and their offsets (``dynamo eval --set temperature=0``);
- ``sampled``: codes sampled at temperature 1 (the default), one draw per window;
and each residual layer's code accuracy under argmax and mean probability of the true code (with
``sequential_codes``, the later layers' probability given the true primary code). A large gap between
``true codes`` and ``argmax`` / ``sampled`` says the code head, not the offsets, limits the policy.
"""

from __future__ import annotations

import argparse

import torch

from dynamo.data.features import store_features
from dynamo.data.store import EpisodeStore
from dynamo.data.windows import PolicyWindows
from dynamo.eval.offline import parse_episodes
from dynamo.policies.pretrained import load_model
from dynamo.policies.vqbet.modeling import offsets_at


@torch.no_grad()
def decompose(policy, batch: dict, seed: int = 0) -> dict:
    """The error ratios and code statistics above for one normalised batch (see the module doc)."""
    c = policy.config
    a = batch["action"][:, -1]                                              # (B, p, da) chunk at the last position
    base = ((a - a.mean(0)) ** 2).mean()
    codes = policy.vqvae.codes(a)                                           # (B, G)
    y = policy._trunk(batch["obs"], batch["goal"])[:, -1]                   # (B, E) the last position
    logits, offsets = policy._logits(y, codes[:, 0]), policy._offsets(y)     # (B, G, C), (B, G, C, p, da)
    n = torch.arange(len(a))[:, None]

    def chunk(k):                                                           # codes (B, G) -> (B, p, da)
        return policy.vqvae.decode(k) + offsets_at(offsets, k)

    probs = torch.softmax(logits, -1)                                       # later layers told the true c_1
    sampled = policy.choose_codes(y, 1.0, torch.Generator().manual_seed(seed))
    argmax = policy.choose_codes(y, 0.0)                                    # with sequential codes, told its own c_1

    def ratio(x):
        return float(((x - a) ** 2).mean() / base)

    return {"recon": ratio(policy.vqvae.decode(codes)), "true codes": ratio(chunk(codes)),
            "argmax": ratio(chunk(argmax)), "sampled": ratio(chunk(sampled)),
            "code accuracy (argmax)": [float((argmax[:, k] == codes[:, k]).float().mean()) for k in range(c.vq_groups)],
            "p(true code)": [float(probs[n[:, 0], k, codes[:, k]].mean()) for k in range(c.vq_groups)]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy")
    ap.add_argument("data")
    ap.add_argument("--episodes", default=None, help="episodes whose windows are scored, 0-based: 0-99 (default: all)")
    ap.add_argument("--windows", type=int, default=4000, help="windows drawn at random (seed 0)")
    args = ap.parse_args()
    policy, meta = load_model(args.policy)
    if policy.name != "vqbet":
        raise SystemExit(f"{args.policy}: a {policy.name} policy, not vqbet")
    c = policy.config
    store = EpisodeStore(args.data)
    feats, _ = store_features(store, meta.get("encoder", "state"), proprio_dims=c.proprio_dims, progress=False)
    w = PolicyWindows(feats, store.array("action"), store.episode_ends, c.obs_horizon, c.pred_horizon)
    episodes = parse_episodes(args.episodes)
    ends = torch.as_tensor(store.episode_ends)
    ep = torch.bucketize(torch.arange(len(w)), ends, right=True)            # the episode of each window
    pool = torch.arange(len(w)) if episodes is None else torch.nonzero(torch.isin(ep, torch.tensor(episodes)))[:, 0]
    idx = pool[torch.randperm(len(pool), generator=torch.Generator().manual_seed(0))[: args.windows]]
    r = decompose(policy, policy.normalize_batch(w.batch(idx), train=False))
    print(f"{args.policy} on {len(idx)} windows of {args.data}"
          + (f" (episodes {args.episodes})" if args.episodes else "") + ", MSE / mean-action MSE:")
    print("  " + "  ".join(f"{k} {r[k]:.3f}" for k in ("recon", "true codes", "argmax", "sampled")))
    print("  code accuracy (argmax) " + " ".join(f"{v:.2f}" for v in r["code accuracy (argmax)"])
          + ", p(true code) " + " ".join(f"{v:.2f}" for v in r["p(true code)"]))


if __name__ == "__main__":
    main()
