"""Is it the head or the embedding? Push-T's pixel heads score 0.05-0.09 where the state head scores 0.54. This
writes stores whose `state` is what a frozen encoder's embedding says linearly of the state: a ridge probe fitted on
the 100 training demos' embeddings (`dynamo probe`'s read-out: alpha chosen on an inner episode split), applied to them and to the held-out demos
100-119. `--keep-agent` keeps the true agent position (dims 0-1) and replaces only the block's (2-4), as the
"+ agent position" heads see it. A VQ-BeT trained on such a store with `--encoder state` has a 5-D input that cannot
identify frames, and holds exactly the embedding's linear precision about the state; its held-out action error
against the true-state head's at the same budget says how much of the pixel heads' gap that precision explains.

python probe_state.py --encoder random --data64 D64 --data120 D120 --out OUT [--keep-agent]
writes OUT/train (from D64) and OUT/heldout (from D120: its first 100 demos are D64's), and OUT/probe.json.
"""
import argparse, json
from pathlib import Path

import numpy as np

from dynamo.data.features import embed_store
from dynamo.data.store import EpisodeStore
from dynamo.data.writer import write_store
from dynamo.encoders import load_encoder
from dynamo.eval.probes import fit_linear_probe, r2_score

p = argparse.ArgumentParser()
p.add_argument("--encoder", required=True)
p.add_argument("--data64", required=True)
p.add_argument("--data120", required=True)
p.add_argument("--out", required=True)
p.add_argument("--keep-agent", action="store_true")
a = p.parse_args()
s64, s120 = EpisodeStore(a.data64), EpisodeStore(a.data120)
enc = load_encoder(a.encoder)
X64, X120 = embed_store(s64, enc), embed_store(s120, enc)
Y64, Y120 = s64.array("state"), s120.array("state")
ep = np.repeat(np.arange(s64.n_episodes), s64.episode_lengths)
predict, alpha = fit_linear_probe(X64, Y64, ep)          # dynamo probe's read-out: alpha on an inner episode split
P64, P120 = predict(X64).astype(np.float32), predict(X120).astype(np.float32)
if a.keep_agent:
    P64[:, :2], P120[:, :2] = Y64[:, :2], Y120[:, :2]
held = np.arange(s120.episode_starts[100], s120.n_steps)
report = {"encoder": a.encoder, "keep_agent": a.keep_agent, "alpha": alpha,
          "heldout_r2": r2_score(Y120[held], P120[held], Y64.mean(0)).tolist(),
          "train_r2": r2_score(Y64, P64).tolist()}
out = Path(a.out); out.mkdir(parents=True, exist_ok=True)
for name, s, P in (("train", s64, P64), ("heldout", s120, P120)):
    def episodes(s=s, P=P):
        for e in range(s.n_episodes):
            d = s.episode(e); b, t = int(s.episode_starts[e]), int(s.episode_ends[e])
            yield {"frames": d["frames"], "state": P[b:t], "action": d["action"]}
    write_store(out / name, episodes(), attrs=dict(s.attrs))
(out / "probe.json").write_text(json.dumps(report, indent=1))
print(json.dumps({k: report[k] for k in ("alpha", "heldout_r2", "train_r2")}))
