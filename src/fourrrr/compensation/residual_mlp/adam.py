"""Full-batch Adam for the residual MLP: :class:`ForeachAdam`, step for step the arithmetic of
``torch.optim.Adam(params, lr, foreach=True)`` with its defaults (β = (0.9, 0.999), ε = 1e-8, no weight
decay, no amsgrad) on CPU tensors, without ``torch.optim``.

Why not ``torch.optim``: its optimizers' methods are wrapped by ``torch._disable_dynamo``, whose first
call imports ``torch._dynamo`` (1.7 s of the 3.5 s of imports of every process that trains, measured on
2 cores; a study's every worker, every ``train_residual.py`` run). Nothing here compiles. The update is
the same sequence of the same ``torch._foreach_*`` calls with the same arguments as torch's
``_multi_tensor_adam``, so the weights are the same bytes (``tests/test_learned.py`` trains with both
and compares them).
"""

from __future__ import annotations

from typing import Any

from fourrrr.compensation.residual_mlp.network import torch_module

ADAM_BETAS = (0.9, 0.999)  # torch.optim.Adam's default moment decays [-]
ADAM_EPS = 1e-8  # torch.optim.Adam's default denominator floor [-]


class ForeachAdam:
    """Adam over ``params`` (a list of leaf tensors with ``requires_grad``) at learning rate ``lr``:
    ``zero_grad()`` (the gradients set to None, as torch's default) and ``step()`` (one update from
    the gradients ``backward`` left)."""

    def __init__(self, params: list[Any], lr: float) -> None:
        torch = torch_module()
        self.params = list(params)
        self.lr = float(lr)
        self.steps = 0
        self.exp_avgs = [torch.zeros_like(p, memory_format=torch.preserve_format) for p in self.params]
        self.exp_avg_sqs = [torch.zeros_like(p, memory_format=torch.preserve_format) for p in self.params]

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    def step(self) -> None:
        torch = torch_module()
        beta1, beta2 = ADAM_BETAS
        with torch.no_grad():
            grads = [p.grad for p in self.params]
            self.steps += 1
            torch._foreach_lerp_(self.exp_avgs, grads, 1 - beta1)
            torch._foreach_mul_(self.exp_avg_sqs, beta2)
            torch._foreach_addcmul_(self.exp_avg_sqs, grads, grads, 1 - beta2)
            # torch keeps the step count in a float tensor and reads it back as a float: exact here
            bias_correction1 = 1 - beta1 ** float(self.steps)
            bias_correction2 = 1 - beta2 ** float(self.steps)
            n = len(self.params)
            step_size = [(self.lr / bias_correction1) * -1] * n  # the scalar-list overloads torch calls
            denom = torch._foreach_sqrt(self.exp_avg_sqs)
            torch._foreach_div_(denom, [bias_correction2**0.5] * n)
            torch._foreach_add_(denom, ADAM_EPS)
            torch._foreach_addcdiv_(self.params, self.exp_avgs, denom, step_size)
