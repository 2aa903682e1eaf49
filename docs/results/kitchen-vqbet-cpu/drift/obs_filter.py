# as run (2026-12-21): python obs_filter.py /work/exp/kitchen/vqbet_state_b_o8 /work/exp/kitchen/data100s_o8 10
# the argmax policy with the observed state unchanged, the kettle quaternion (dims 26-29) set to the demos' mean, or every dim clipped to the demos' range
import numpy as np, sys
from dynamo.data.store import EpisodeStore
from dynamo.envs import kitchen as kt
from dynamo.envs.episode import run_episode
from dynamo.eval.rollout import eval_seed
from dynamo.policies.deploy import load_policy
pol_path, data = sys.argv[1], sys.argv[2]
s=EpisodeStore(data); demo=s.array('state').astype(np.float64)
lo,hi,mean=demo.min(0),demo.max(0),demo.mean(0)
class Filtered:
    def __init__(self, p, mode): self.p, self.mode = p, mode
    def __getattr__(self, k): return getattr(self.p, k)
    def reset(self): return self.p.reset()
    def act(self, obs):
        st = np.array(obs['state'], dtype=np.float64)
        if self.mode == 'quat_mean': st[26:30] = mean[26:30]
        if self.mode == 'clip': st = np.clip(st, lo, hi)
        return self.p.act({**obs, 'state': st.astype(np.float32)})
env=kt.make_env(image_size=16, render=False)
N=int(sys.argv[3]) if len(sys.argv)>3 else 10
for mode in ['none','quat_mean','clip']:
    pol=Filtered(load_policy(pol_path, overrides={'temperature':0}), mode)
    ks=[]
    for i in range(N):
        run=run_episode(env,pol,eval_seed(0,i),400); ks.append(min(4,len(run['infos'][-1]['completed'])))
    print(mode, np.mean(ks), ks, flush=True)
