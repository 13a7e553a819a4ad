"""AdamW (Loshchilov & Hutter), step for step what `torch.optim.AdamW` computes on one device.

Why not `torch.optim.AdamW`: constructing any `torch.optim` optimizer imports `torch._dynamo`,
which takes 2–5 s on a busy two-core machine — more than the whole physics-only optimisation of a
48-frame clip. This is the same update (torch's single-tensor path, decoupled weight decay, no
AMSGrad), written with the same elementwise operations in the same order (applied to all
parameters at once with foreach operations), so results agree bit for bit.
"""

from __future__ import annotations

from typing import Any

import torch


class AdamW:
    """Minimal AdamW over parameter groups: dicts with "params" (tensors with requires_grad)
    and "lr"; ``param_groups[i]["lr"]`` may be changed between steps (schedules)."""

    def __init__(self, groups: list[dict], betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 weight_decay: float = 1e-2):
        self.param_groups: list[dict[str, Any]] = [dict(g, params=list(g["params"])) for g in groups]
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
        """One update of every parameter that has a gradient (each counts its own steps).

        The parameters are updated together with torch's foreach operations (one call per
        operation for all of them, not per parameter): elementwise the same arithmetic."""
        beta1, beta2 = self.betas
        params, grads, exp_avgs, exp_avg_sqs, lrs, steps = [], [], [], [], [], []
        for group in self.param_groups:
            for p in group["params"]:
                if p.grad is None:
                    continue
                state = self._state.setdefault(id(p), [0, torch.zeros_like(p), torch.zeros_like(p)])
                state[0] += 1
                params.append(p); grads.append(p.grad); exp_avgs.append(state[1]); exp_avg_sqs.append(state[2])
                lrs.append(group["lr"]); steps.append(float(state[0]))
        if not params:
            return
        torch._foreach_mul_(params, [1 - lr * self.weight_decay for lr in lrs])
        torch._foreach_lerp_(exp_avgs, grads, 1 - beta1)
        torch._foreach_mul_(exp_avg_sqs, beta2)
        torch._foreach_addcmul_(exp_avg_sqs, grads, grads, value=1 - beta2)
        step_sizes = [-lr / (1 - beta1 ** n) for lr, n in zip(lrs, steps)]
        bias_correction2_sqrt = [(1 - beta2 ** n) ** 0.5 for n in steps]
        denoms = torch._foreach_sqrt(exp_avg_sqs)
        torch._foreach_div_(denoms, bias_correction2_sqrt)
        torch._foreach_add_(denoms, self.eps)
        torch._foreach_addcdiv_(params, exp_avgs, denoms, step_sizes)
