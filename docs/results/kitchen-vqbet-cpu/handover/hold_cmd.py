"""Share of the expert's commands that only hold the arm (|a - gravity feed-forward| < 0.05 on every arm joint,
the command the stalled policies give) and the longest run of them, per handover value, on noisy (DART) demos.
python hold_cmd.py N NOISE H1 H2 ..."""
import sys, numpy as np
from dynamo.envs import kitchen as K
from dynamo.envs.episode import run_episode
n, noise = int(sys.argv[1]), float(sys.argv[2])
for h in map(float, sys.argv[3:]):
    share, runs, succ, lens = [], [], [], []
    for seed in range(n):
        env = K.make_env(image_size=8, render=False, handover=h, action_noise=noise)
        ex = K.make_expert(env); near = []
        def act(obs):
            ff = env.data.qfrc_bias[:7] / ex.kp / env.dt / 2.0
            a = ex.act(obs); near.append(np.abs(a[:7] - ff).max() < 0.05); return a
        wrap = type("W", (), {"reset": lambda self: ex.reset(), "act": lambda self, obs: act(obs)})()
        ep = run_episode(env, wrap, seed, K.MAX_STEPS, terminal_action=K.TERMINAL_ACTION)
        env.close()
        s = np.array(near)
        r = m = 0
        for v in s:
            r = r + 1 if v else 0; m = max(m, r)
        share.append(s.mean()); runs.append(m); lens.append(len(s))
        succ.append(K.episode_metrics(ep["infos"])["success"])
    print(f"handover {h}: success {np.mean(succ):.2f}, length {np.mean(lens):.0f}, hold commands {np.mean(share):.3f}, "
          f"longest hold run {np.mean(runs):.1f} (max {max(runs)})", flush=True)
