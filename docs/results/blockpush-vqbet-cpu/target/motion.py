"""How often the task objects move, per frame, in a store (python target/motion.py STORE ENV): the share of steps in
which an object's position changes by more than 1 % of its range over the store, beside the same for the effector.
A dynamics objective can predict a frame whose object does not move without reading the object."""
import sys
import numpy as np
from dynamo.data.store import EpisodeStore
st = EpisodeStore(sys.argv[1]); env = sys.argv[2]
dims = {"blockpush": {"effector": [0, 1], "red block": [2, 3], "green block": [5, 6]},
        "pusht": {"agent": [0, 1], "block": [2, 3]}}[env]
S = st.array("state"); ends = np.cumsum(st.episode_lengths)
same_ep = np.ones(len(S) - 1, bool); same_ep[ends[:-1] - 1] = False          # no step across an episode boundary
for name, d in dims.items():
    x = S[:, d]; rng = x.max(0) - x.min(0)
    step = np.abs(np.diff(x, axis=0))[same_ep] / rng
    print(f"{env} {name}: moves in {(step.max(1) > 0.01).mean():.1%} of steps; mean step {step.mean():.4f} of its range")
