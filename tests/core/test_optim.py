"""FlatAdam: torch.optim.Adam's arithmetic on one flat tensor, and checkpoints written by torch's Adam."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable

import torch
from torch import nn

from armforge.rl.optim import FlatAdam, load_adam_state


def _net(seed: int) -> nn.Sequential:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(7, 33), nn.ReLU(), nn.Linear(33, 5), nn.ReLU(), nn.Linear(5, 1))


def _step(net: nn.Module, opt: object, x: torch.Tensor) -> None:
    opt.zero_grad()  # type: ignore[attr-defined]
    loss = (net(x) ** 2).mean() + net(x).sum() * 0.1
    loss.backward()
    opt.step()  # type: ignore[attr-defined]


def _twins(seed: int, steps: int, inputs: Callable[[torch.Tensor], torch.Tensor] = lambda x: x,
           ) -> tuple[nn.Sequential, FlatAdam, nn.Sequential]:
    """Two copies of one net, stepped by FlatAdam and by torch's Adam on the same batches (passed through
    `inputs`): (FlatAdam's net, FlatAdam, torch Adam's net)."""
    ours, theirs = _net(seed), _net(seed)
    flat = FlatAdam(ours.parameters(), lr=1e-3)
    reference = torch.optim.Adam(theirs.parameters(), lr=1e-3, foreach=True)
    gen = torch.Generator().manual_seed(seed + 1)
    for _ in range(steps):
        x = inputs(torch.randn(16, 7, generator=gen))
        _step(ours, flat, x)
        _step(theirs, reference, x)
    return ours, flat, theirs


def _same(a: nn.Module, b: nn.Module) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True))


def test_flat_adam_steps_exactly_as_torch_adam() -> None:
    ours, _, theirs = _twins(0, 50)
    assert _same(ours, theirs)
    assert not torch.equal(ours[0].weight, _net(0)[0].weight)  # it did move


def test_a_checkpoint_of_torch_adam_resumes_exactly() -> None:
    """Hybrid and SAC checkpoints written before FlatAdam hold torch's Adam state; they resume to the same steps."""
    theirs = _net(2)
    reference = torch.optim.Adam(theirs.parameters(), lr=1e-3, foreach=True)
    gen = torch.Generator().manual_seed(3)
    batches = [torch.randn(16, 7, generator=gen) for _ in range(20)]
    for x in batches[:10]:
        _step(theirs, reference, x)
    sd = reference.state_dict()
    saved = {"state": [[int(k), v] for k, v in sd["state"].items()], "param_groups": sd["param_groups"]}
    ours = copy.deepcopy(theirs)
    flat = FlatAdam(ours.parameters(), lr=1e-3)
    load_adam_state(flat, saved)
    assert flat.steps == 10
    for x in batches[10:]:
        _step(ours, flat, x)
        _step(theirs, reference, x)
    assert _same(ours, theirs)
    restored = FlatAdam(copy.deepcopy(ours).parameters(), lr=1e-3)
    load_adam_state(restored, flat.state_dict())  # its own format round-trips
    assert restored.steps == 20 and torch.equal(restored.exp_avg, flat.exp_avg)


def test_moments_at_zero_and_subnormal_step_as_torch_adam() -> None:
    """Weights no gradient reaches (inputs that are always 0, as the one-hot arrangement's unused columns) keep a
    zero second moment, and tiny gradients give subnormal ones: FlatAdam's fast square root of those still steps
    bit for bit as torch's Adam."""

    def inputs(x: torch.Tensor) -> torch.Tensor:
        x[:, :3] = 0.0  # these inputs' weights never get a gradient
        x[:, 3] *= 1e-19  # these get ~1e-20: second moments ~1e-43, subnormal
        return x

    ours, flat, theirs = _twins(4, 60, inputs)
    v = flat.exp_avg_sq
    assert bool((v == 0).any()) and bool(((v > 0) & (v < torch.finfo(torch.float32).tiny)).any())
    plain = torch.sqrt(v).div_(math.sqrt(1.0 - 0.999 ** flat.steps)).add_(1e-8)  # the textbook denominator
    assert torch.equal(flat._denom, plain)
    assert _same(ours, theirs)


def test_the_norm_of_norms_clip_is_clip_grad_norm_s() -> None:
    """`step(max_grad_norm, norm_of_norms=True)` clips as `nn.utils.clip_grad_norm_` does before torch's Adam, bit
    for bit, a parameter without a gradient (an unused layer) left out of the norm as torch leaves it out; the
    flat norm (the DQN's clip) rounds differently."""

    def run(clip: str) -> nn.Sequential:
        net = _net(5)
        unused = nn.Linear(3, 2)  # in the optimiser, never in the loss: its grad stays None
        params = [*net.parameters(), *unused.parameters()]
        flat = FlatAdam(params, lr=1e-3) if clip != "torch" else None
        reference = torch.optim.Adam(params, lr=1e-3, foreach=True) if clip == "torch" else None
        gen = torch.Generator().manual_seed(6)
        for _ in range(40):
            x = torch.randn(16, 7, generator=gen) * 30.0  # large gradients: the clip scales every step
            for p in params:
                p.grad = None
            loss = (net(x) ** 2).mean()
            loss.backward()
            if reference is not None:
                norm = nn.utils.clip_grad_norm_(params, 0.7)
                assert float(norm) > 0.7
                reference.step()
            else:
                flat.step(0.7, norm_of_norms=clip == "norm of norms")  # type: ignore[union-attr]
        assert unused.weight.grad is None
        return net

    theirs = run("torch")
    assert _same(run("norm of norms"), theirs)
    assert not _same(run("flat"), theirs)
