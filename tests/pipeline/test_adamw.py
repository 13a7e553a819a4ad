"""Our AdamW against torch.optim.AdamW: the same numbers, step for step."""

import torch

from pipeline.adamw import AdamW


def test_adamw_matches_torch_bit_for_bit_with_groups_schedules_and_missing_grads():
    torch.manual_seed(0)
    a = [torch.randn(5, 3, requires_grad=True), torch.randn(7, requires_grad=True)]
    b = [t.detach().clone().requires_grad_(True) for t in a]
    ours = AdamW([{"params": [a[0]], "lr": 0.05}, {"params": [a[1]], "lr": 0.01}], weight_decay=0.03)
    ref = torch.optim.AdamW([{"params": [b[0]], "lr": 0.05}, {"params": [b[1]], "lr": 0.01}], weight_decay=0.03)
    target = torch.randn(5, 3)
    for it in range(25):
        for opt, (p, q) in ((ours, a), (ref, b)):
            for g in opt.param_groups:
                g["lr"] *= 0.97                                   # a schedule changes lr between steps
            opt.zero_grad(set_to_none=True)
            loss = ((p - target) ** 2).sum() + (0 if it % 4 == 1 else (q.sin() ** 2).sum())
            loss.backward()                                       # q gets no gradient every 4th step
            opt.step()
        assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1]), it
    assert float(((a[0].detach() - target) ** 2).sum()) < float((target ** 2).sum())
