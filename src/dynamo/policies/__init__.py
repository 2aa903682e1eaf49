"""Policy heads on frozen embeddings: VQ-BeT, Diffusion Policy, MLP with action chunking, kNN (VINN), and BAKU
(multi-task: task-conditioned transformer with temporal ensembling; tasks resolved by :mod:`dynamo.policies.tasks`).

- :mod:`dynamo.policies.base` — the interface: ``PolicyConfig``, ``Policy``, training ``Phase``
- :mod:`dynamo.policies.factory` — the registry: ``make_policy_config(name, preset)``, ``make_policy``
- :mod:`dynamo.policies.train` — ``fit`` (the one training loop) and ``train_policy`` (``dynamo train-policy``)
- :mod:`dynamo.policies.pretrained` — ``save_policy`` / ``load_model``: safetensors + JSON
- :mod:`dynamo.policies.deploy` — ``load_policy(dir)``: encoder + head + history + action queue
- :mod:`dynamo.policies.export` — one TorchScript / ONNX file, and the same loop around it
- one folder per policy with ``configuration.py`` (dataclass + per-env presets) and ``modeling.py``

The training windows are :class:`dynamo.data.windows.PolicyWindows`; the features (embedding cache beside the
dataset, or ``--encoder state``: ground-truth state) come from :mod:`dynamo.data.features`.

Reference row, Push-T with ``--encoder state`` (140 scripted-expert demos at 64 px, ``--preset pusht-state``,
1 CPU thread, 50 evaluation episodes, mean final coverage / success): kNN 1-NN with 12-action chunks 0.65 / 60%
(no training); MLP 16k steps (4 min) 0.62 / 32%; VQ-BeT 6k prior steps (7.5 min) 0.54 / 16%; Diffusion Policy
(2-layer, 2k steps, 10 DDPM inference steps) 0.06 / 0%. The parametric heads were still improving with steps
(MLP 4k -> 0.31, 8k -> 0.56, 16k -> 0.62): these are CPU budgets, far below the paper's (thousands of epochs).
On 100 demos VQ-BeT needs 24k prior steps (0.54 ± 0.03 over 3 x 50 rollouts; 6k: 0.35), now the ``pusht`` default;
the per-env VQ-BeT defaults are in ``policies/vqbet/configuration.py`` and docs/results/<env>-vqbet-cpu.
"""

from dynamo.policies.factory import POLICIES, make_policy, make_policy_config, policy_class
from dynamo.policies.pretrained import load_model, save_policy
from dynamo.policies.train import fit, train_policy

__all__ = ["POLICIES", "fit", "load_model", "make_policy", "make_policy_config", "policy_class", "save_policy",
           "train_policy"]
