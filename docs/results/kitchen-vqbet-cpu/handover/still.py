"""Expert demos at several handover values: success, length, and the share of steps where the arm stands still
(max joint move < 0.005 rad in the step) outside the final terminal hold. python still.py N H1 H2 ... [--noise S]"""
import sys, numpy as np
from dynamo.envs import kitchen as K
args = sys.argv[1:]
noise = 0.0
if "--noise" in args:
    i = args.index("--noise"); noise = float(args[i + 1]); del args[i:i + 2]
n = int(args[0])
for h in map(float, args[1:]):
    succ, lens, still, runs = [], [], [], []
    for seed in range(n):
        env = K.make_env(image_size=8, render=False, handover=h, action_noise=noise)
        ep = K.expert_episode(seed, 8, env=env); env.close()
        q = ep["state"][:, :7]
        dq = np.abs(np.diff(q, axis=0)).max(1)
        s = dq < 0.005
        succ.append(ep["success"]); lens.append(len(q)); still.append(s.mean())
        # longest run of still steps
        r = m = 0
        for v in s:
            r = r + 1 if v else 0; m = max(m, r)
        runs.append(m)
    print(f"handover {h}: success {np.mean(succ):.2f}, length {np.mean(lens):.0f}, still steps {np.mean(still):.3f}, "
          f"longest still run {np.mean(runs):.1f}", flush=True)
