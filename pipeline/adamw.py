"""AdamW (Loshchilov & Hutter), step for step what `torch.optim.AdamW` computes on one device.

Why not `torch.optim.AdamW`: constructing any `torch.optim` optimizer imports `torch._dynamo`,
which takes 2–5 s on a busy two-core machine — more than the whole physics-only optimisation of a
48-frame clip. This is the same update (torch's single-tensor path, decoupled weight decay, no
AMSGrad), written with the same tensor operations in the same order, so results agree bit for bit.
"""

from __future__ import annotations

import torch


class AdamW:
    """Minimal AdamW over parameter groups: dicts with "params" (tensors with requires_grad)
    and "lr"; ``param_groups[i]["lr"]`` may be changed between steps (schedules)."""

    def __init__(self, groups: list[dict], betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 weight_decay: float = 1e-2):
        self.param_groups = [dict(g, params=list(g["params"])) for g in groups]
        self.betas, self.eps, self.weight_decay = betas, eps, weight_decay
        self._state: dict[int, list] = {}          # id(param) → [steps, exp_avg, exp_avg_sq]

    def zero_grad(self, set_to_none: bool = True) -> None:
        for group in self.param_groups:
            for p in group["params"]:
                if set_to_none:
                    p.grad = None
                elif p.grad is not None:
                    p.grad.zero_()

    @torch.no_grad()
    def step(self) -> None:
        """One update of every parameter that has a gradient (each counts its own steps)."""
        beta1, beta2 = self.betas
        for group in self.param_groups:
            lr = group["lr"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                state = self._state.setdefault(id(p), [0, torch.zeros_like(p), torch.zeros_like(p)])
                state[0] += 1
                steps, exp_avg, exp_avg_sq = state
                p.mul_(1 - lr * self.weight_decay)
                exp_avg.lerp_(p.grad, 1 - beta1)
                exp_avg_sq.mul_(beta2).addcmul_(p.grad, p.grad, value=1 - beta2)
                step_size = lr / (1 - beta1 ** float(steps))
                bias_correction2_sqrt = (1 - beta2 ** float(steps)) ** 0.5
                denom = (exp_avg_sq.sqrt() / bias_correction2_sqrt).add_(self.eps)
                p.addcdiv_(exp_avg, denom, value=-step_size)
