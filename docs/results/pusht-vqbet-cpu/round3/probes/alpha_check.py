import numpy as np, json, glob, sys
from dynamo.data.store import EpisodeStore
from dynamo.data.windows import split_episodes
from dynamo.eval.probes import ridge_fit, ridge_predict, r2_score, _episode_mask
st = EpisodeStore("data64")
tr, te = split_episodes(st.n_episodes, 0.1, 0)
mtr, mte = _episode_mask(st, tr), _episode_mask(st, te)
ep = np.repeat(np.arange(st.n_episodes), st.episode_lengths)[mtr]
Y = st.array("state"); Ytr, Yte = Y[mtr], Y[mte]
for f in sorted(glob.glob("data64.embeddings/*.json")):
    enc = json.load(open(f))["encoder"]
    if "random" not in enc: continue
    X = np.load(f[:-5] + ".npy"); Xtr, Xte = X[mtr], X[mte]
    mu, sd = Xtr.mean(0), Xtr.std(0) + 1e-6
    Z, Zte = (Xtr - mu) / sd, (Xte - mu) / sd
    iv = np.isin(ep, np.unique(ep)[::5])
    print(enc, "min sd", f"{Xtr.std(0).min():.2e}", "n sd<1e-4:", int((Xtr.std(0) < 1e-4).sum()), "rank-ish:", int((np.linalg.svd(Z[:3000], compute_uv=False) > 1e-3 * 50).sum()))
    for a in (1e-2, 1e-1, 1, 10, 100, 1000, 1e4, 1e5):
        Wi = ridge_fit(Z[~iv], Ytr[~iv], a); inner = r2_score(Ytr[iv], ridge_predict(Z[iv], Wi), Ytr[~iv].mean(0))
        W = ridge_fit(Z, Ytr, a); held = r2_score(Yte, ridge_predict(Zte, W), Ytr.mean(0))
        print(f"  alpha {a:g}: inner {np.round(inner,2)}  held-out {np.round(held,2)}")
