"""The optimiser every learner steps with: Adam over parameters that live in one flat tensor.

`FlatAdam` does torch.optim.Adam's arithmetic (no weight decay, no amsgrad), element by element the same,
in a dozen tensor operations per step instead of a dozen per parameter: on these small networks each
operation's overhead, not its arithmetic, is the cost. Measured: a hybrid run of 300 episodes gives the
same tensors with it as with torch's Adam (foreach), and the DQN has used it since issue 14.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import torch

_SMALLEST_NORMAL = torch.finfo(torch.float32).tiny


class FlatAdam:
    """Adam (torch.optim.Adam's update, no weight decay) over parameters that live in ONE flat tensor,
    with the gradient-norm clip of `clip_grad_norm_`: a step is a dozen tensor operations, not a dozen per
    parameter (on these small networks each operation's overhead, not its arithmetic, is the cost).

    Construction moves the parameters' data into the flat tensor (each parameter becomes a view of it), so
    load_state_dict / copying into the module keeps working.
    """

    def __init__(self, parameters: Iterable[torch.Tensor], *, lr: float,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> None:
        self.params = list(parameters)
        self.lr, self.betas, self.eps = lr, betas, eps
        total = sum(p.numel() for p in self.params)
        self.flat = torch.zeros(total)
        offset = 0
        with torch.no_grad():
            for p in self.params:
                n = p.numel()
                self.flat[offset:offset + n].copy_(p.data.reshape(-1))
                p.data = self.flat[offset:offset + n].view_as(p)
                offset += n
        self.exp_avg = torch.zeros(total)
        self.exp_avg_sq = torch.zeros(total)
        self._grad = torch.zeros(total)
        self._grad_views = [g.view_as(p) for g, p in zip(
            self._grad.split([p.numel() for p in self.params]), self.params, strict=True)]
        """Each parameter's part of `_grad`, for the norm-of-norms clip."""
        self._denom = torch.zeros(total)
        """Work tensors the size of the parameters, written in place every step: a fresh tensor of this size
        is a fresh allocation (page faults, measured ~4x the cost of its sqrt), the same arithmetic either way."""
        self.steps = 0

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    def step(self, max_grad_norm: float | None = None, *, norm_of_norms: bool = False) -> None:
        """One Adam step on the current gradients (missing ones count as 0), clipped to `max_grad_norm`.

        The clip scales by max_grad_norm / (|g| + 1e-6), at most 1. |g| is the norm of the flat gradient, or with
        `norm_of_norms` the norm of the parameters' gradient norms, each over the parameters that have a gradient:
        `nn.utils.clip_grad_norm_`'s arithmetic bit for bit (tests/core/test_optim.py), in a few operations on the
        flat gradient instead of its per-parameter bookkeeping.
        """
        with torch.no_grad():
            grad = torch.cat([p.grad.reshape(-1) if p.grad is not None else torch.zeros(p.numel())
                              for p in self.params], out=self._grad)
            if max_grad_norm is not None:
                if norm_of_norms:
                    norms = torch._foreach_norm([v for v, p in zip(self._grad_views, self.params, strict=True)
                                                 if p.grad is not None], 2.0)
                    norm = torch.linalg.vector_norm(torch.stack(norms), 2.0)
                else:
                    norm = grad.norm()
                grad.mul_((max_grad_norm / (norm + 1e-6)).clamp(max=1.0))
            beta1, beta2 = self.betas
            self.steps += 1
            self.exp_avg.lerp_(grad, 1.0 - beta1)
            self.exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
            step_size = self.lr / (1.0 - beta1 ** self.steps)
            # sqrt of the second moment, its zeros (parameters no gradient has reached: the one-hot inputs'
            # weights) and subnormals raised to the smallest normal float first: torch's sqrt takes a slow path
            # on them (measured 3.5x the time on a critic's moments), and any value below that is far under
            # half an ulp of eps, so denom = ... + eps comes out bit for bit the same.
            denom = torch.clamp(self.exp_avg_sq, min=_SMALLEST_NORMAL, out=self._denom).sqrt_()
            denom.div_(math.sqrt(1.0 - beta2 ** self.steps))
            self.flat.addcdiv_(self.exp_avg, denom.add_(self.eps), value=-step_size)

    def state_dict(self) -> dict[str, Any]:
        return {"exp_avg": self.exp_avg.clone(), "exp_avg_sq": self.exp_avg_sq.clone(), "steps": self.steps}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.exp_avg.copy_(state["exp_avg"])
        self.exp_avg_sq.copy_(state["exp_avg_sq"])
        self.steps = int(state["steps"])


def load_adam_state(opt: FlatAdam, state: Mapping[str, Any]) -> None:
    """Restore `opt` from its `state_dict()`, or from torch.optim.Adam's state as checkpoints written before
    FlatAdam stored it ({"state": [[index, {"step", "exp_avg", "exp_avg_sq"}], ...], "param_groups": ...}):
    the moments concatenated in parameter order, the step count of the first parameter (all step together)."""
    if "param_groups" in state:
        per = {int(k): v for k, v in state["state"]}
        if len(per) not in (0, len(opt.params)):
            raise ValueError("the optimiser state does not match the parameters")
        if not per:
            state = {"exp_avg": torch.zeros_like(opt.exp_avg), "exp_avg_sq": torch.zeros_like(opt.exp_avg_sq),
                     "steps": 0}
        else:
            state = {key: torch.cat([per[i][key].reshape(-1) for i in range(len(opt.params))])
                     for key in ("exp_avg", "exp_avg_sq")} | {"steps": int(float(per[0]["step"]))}
    opt.load_state_dict(dict(state))
