"""LARS (You et al. 2017, "Large batch training of convolutional networks"), as BYOL and MoCo-v3 use it.

For every parameter tensor w with gradient g (SGD with momentum mu and a layer-wise trust ratio):

    u   = g + wd * w                                  weight decay folded into the update
    eta = trust * ||w|| / ||u||   (1 when either norm is 0)
    m   = mu * m + eta * u
    w   = w - lr * m

Biases and normalisation parameters (tensors with ndim <= 1) get neither weight decay nor the trust ratio
(plain SGD with momentum), as in both papers. The trainer sets ``lr`` per step (warmup + cosine).
"""

from __future__ import annotations

import torch


class LARS(torch.optim.Optimizer):
    def __init__(self, params, lr: float = 0.0, weight_decay: float = 0.0, momentum: float = 0.9,
                 trust_coefficient: float = 0.001):
        super().__init__(params, dict(lr=lr, weight_decay=weight_decay, momentum=momentum,
                                      trust_coefficient=trust_coefficient))

    @torch.no_grad()
    def step(self, closure=None):
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for g in self.param_groups:
            for w in g["params"]:
                if w.grad is None:
                    continue
                u = w.grad
                if w.ndim > 1:
                    u = u.add(w, alpha=g["weight_decay"])
                    w_norm, u_norm = torch.linalg.vector_norm(w), torch.linalg.vector_norm(u)
                    eta = torch.where((w_norm > 0) & (u_norm > 0), g["trust_coefficient"] * w_norm / u_norm,
                                      torch.ones_like(w_norm))
                    u = u * eta
                state = self.state[w]
                if "mu" not in state:
                    state["mu"] = torch.zeros_like(w)
                m = state["mu"]
                m.mul_(g["momentum"]).add_(u)
                w.add_(m, alpha=-g["lr"])
        return loss


def lars_for(objective: torch.nn.Module, cfg, momentum: float = 0.9, lr_batch_scaling: bool = True) -> LARS:
    """LARS over the objective's trainable parameters with cfg.lr / cfg.weight_decay.

    lr_batch_scaling: BYOL and MoCo-v3 state the learning rate for batch 256 (lr = base_lr * batch / 256);
    the trainer multiplies every group's lr by its ``lr_scale``, so the scaled value is what is applied.
    """
    params = [p for p in objective.parameters() if p.requires_grad]
    scale = cfg.batch_size / 256.0 if lr_batch_scaling else 1.0
    return LARS([{"params": params, "lr_scale": scale}], lr=cfg.lr * scale, weight_decay=cfg.weight_decay,
                momentum=momentum)
