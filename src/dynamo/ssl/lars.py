"""LARS (You et al. 2017, "Large batch training of convolutional networks"), as BYOL and MoCo-v3 use it.

For every parameter tensor w with gradient g (SGD with momentum mu and a layer-wise trust ratio):

    u   = g + wd * w                                  weight decay folded into the update
    eta = trust * ||w|| / ||u||   (1 when either norm is 0)
    m   = mu * m + eta * u
    w   = w - lr * m

Biases and normalisation parameters (tensors with ndim <= 1) get neither weight decay nor the trust ratio
(plain SGD with momentum), as in both papers. The trainer sets ``lr`` per step (warmup + cosine).
The step builds u in place in each ``.grad`` (foreach ops, one pass per op): grads are consumed by a step.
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
            params = [w for w in g["params"] if w.grad is not None]
            if not params:
                continue
            for w in params:
                if "mu" not in self.state[w]:
                    self.state[w]["mu"] = torch.zeros_like(w)
            # u = g (+ wd * w, scaled by the trust ratio, for weight tensors), built in place in .grad (the trainer
            # clears grads before every backward); one fused pass per op over all tensors (foreach)
            ws = [w for w in params if w.ndim > 1]
            if ws:
                us = [w.grad for w in ws]
                torch._foreach_add_(us, ws, alpha=g["weight_decay"])
                wn = torch.stack(torch._foreach_norm(ws))
                un = torch.stack(torch._foreach_norm(us))
                eta = torch.where((wn > 0) & (un > 0), g["trust_coefficient"] * wn / un, torch.ones_like(wn))
                torch._foreach_mul_(us, list(eta.unbind()))
            us = [w.grad for w in params]
            mus = [self.state[w]["mu"] for w in params]
            torch._foreach_mul_(mus, g["momentum"])
            torch._foreach_add_(mus, us)
            torch._foreach_add_(params, mus, alpha=-g["lr"])
        return loss


def lars_for(objective: torch.nn.Module, cfg, momentum: float = 0.9, lr_batch_scaling: bool = True) -> LARS:
    """LARS over the objective's trainable parameters with cfg.lr / cfg.weight_decay (``cfg.optimizer ==
    "adamw"``: plain AdamW instead, for BYOL / MoCo-v3 runs that ask for it).

    lr_batch_scaling: BYOL and MoCo-v3 state the learning rate for batch 256 (lr = base_lr * batch / 256);
    the trainer multiplies every group's lr by its ``lr_scale``, so the scaled value is what is applied.
    """
    params = [p for p in objective.parameters() if p.requires_grad]
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=cfg.lr, betas=tuple(cfg.betas), weight_decay=cfg.weight_decay)
    scale = cfg.batch_size / 256.0 if lr_batch_scaling else 1.0
    return LARS([{"params": params, "lr_scale": scale}], lr=cfg.lr * scale, weight_decay=cfg.weight_decay,
                momentum=momentum)
