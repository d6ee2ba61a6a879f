"""The same gradient step in fewer calls: what every sb3-aen learner's ``train`` shares (issue 26).

On the lift's sizes (128-unit layers, batch 256, one CPU thread) about half of a gradient step is matrix
products; most of the rest is per-call overhead around them: the per-tensor loop of Adam, SB3's
``polyak_update`` (two calls per tensor, and a fresh ``parameters()`` walk per network per step),
``set_training_mode`` (a recursive module walk through ``nn.Module.__setattr__``, twice per env step: once
in ``train``, once in ``predict``). Each replacement below does the same arithmetic on the same tensors in
the same order, so training stays bit-identical (``benchmarks/check_same_result.py --compare`` says "same"):

- :func:`use_foreach_adam`: Adam's multi-tensor ("foreach") implementation, the one torch picks by default
  on GPU: the same element-wise operations per tensor, batched into one call per operation.
- :class:`SoftUpdate`: ``target <- (1 - tau) target + tau param`` for all target networks of a learner at
  once with ``torch._foreach_mul_`` / ``torch._foreach_add_`` (SB3's two operations, in its order), the
  parameter lists collected once instead of every step.
- :class:`TrainingModeSwitch`: ``nn.Module.train(mode)`` for fixed module trees as one flat loop.

Not here, because it changes the floating-point order: Adam's ``fused=True`` (opt in with
``policy_kwargs=dict(optimizer_kwargs=dict(fused=True))``; docs/benchmarks_update.md has its figures).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import torch as th
from stable_baselines3.common.policies import BaseModel
from torch import nn

TensorPair = tuple[Iterable[th.Tensor], Iterable[th.Tensor]]


def use_foreach_adam(optimizers: Iterable[th.optim.Optimizer]) -> None:
    """Run each optimizer's multi-tensor implementation where it has one and the user chose none.

    Called with SB3's learning-rate update at the start of every ``train``, so it also covers optimizers
    restored from zips saved before it existed. An explicit ``foreach=False`` or ``fused=True`` is kept.
    """
    for optimizer in optimizers:
        for group in optimizer.param_groups:
            if group.get("foreach", False) is None and not group.get("fused"):
                group["foreach"] = True


class SoftUpdate:
    """Polyak averaging of a learner's target networks, all tensors in two calls.

    ``params`` and ``stats`` are ``(online, target)`` pairs of tensor lists: parameters move by the tau given at
    each call, batch-norm statistics are copied (tau = 1, as SB3 does). The lists are read when the object is
    built: build it again when the networks are replaced (:func:`soft_update` keeps one per policy).
    """

    def __init__(self, params: Sequence[TensorPair], stats: Sequence[TensorPair] = ()) -> None:
        self._params = self._flatten(params)
        self._stats = self._flatten(stats)

    @staticmethod
    def _flatten(pairs: Sequence[TensorPair]) -> tuple[list[th.Tensor], list[th.Tensor]]:
        sources: list[th.Tensor] = []
        targets: list[th.Tensor] = []
        for online, target in pairs:
            online, target = list(online), list(target)
            if len(online) != len(target):
                raise ValueError(f"SoftUpdate: {len(online)} online tensors against {len(target)} target tensors")
            sources.extend(online)
            targets.extend(target)
        return sources, targets

    def __call__(self, tau: float) -> None:
        with th.no_grad():
            for (sources, targets), rate in ((self._params, tau), (self._stats, 1.0)):
                if targets:
                    # SB3's polyak_update per tensor: target.mul_(1 - tau); th.add(target, source, alpha=tau, out=target)
                    th._foreach_mul_(targets, 1 - rate)
                    th._foreach_add_(targets, sources, alpha=rate)


class TrainingModeSwitch:
    """``root.train(mode)`` for each root module, without the recursive walk.

    ``nn.Module.train`` visits every submodule through generators and ``nn.Module.__setattr__``; SB3 calls it
    on the actor and the critics at every ``train`` and every ``predict``. The modules are listed once; a
    module class with its own ``train`` (or a root with its own ``set_training_mode``) makes the switch fall
    back to the normal calls, so such modules keep their behaviour.
    """

    def __init__(self, roots: Sequence[nn.Module]) -> None:
        self.roots = tuple(roots)
        modules = {id(m): m for root in self.roots for m in root.modules()}
        self._flat = all(type(m).train is nn.Module.train for m in modules.values()) and all(
            getattr(type(root), "set_training_mode", None) in (None, BaseModel.set_training_mode) for root in self.roots
        )
        self._modules = tuple(modules.values())

    def covers(self, roots: Sequence[nn.Module]) -> bool:
        """Whether this switch was built for exactly these module objects (not replaced since)."""
        return len(roots) == len(self.roots) and all(a is b for a, b in zip(roots, self.roots, strict=True))

    def __call__(self, mode: bool) -> None:
        if not self._flat:
            for root in self.roots:
                root.train(mode)
            return
        mode = bool(mode)
        for module in self._modules:
            # what nn.Module.train sets; a plain attribute, so __setattr__'s parameter/buffer checks are moot
            module.__dict__["training"] = mode


# Both caches live on the policy: they hold the policy's own modules and tensors, are rebuilt with it (``load``
# builds a new one), and SB3 saves a policy as its state_dict, so they never reach a zip.
def set_training_mode(policy: nn.Module, roots: Sequence[nn.Module], mode: bool) -> None:
    """SB3's ``policy.set_training_mode(mode)``: each root network's ``train(mode)``, then ``policy.training``."""
    switch = policy.__dict__.get("_sb3_aen_mode_switch")
    if switch is None or not switch.covers(roots):
        switch = policy.__dict__["_sb3_aen_mode_switch"] = TrainingModeSwitch(roots)
    switch(mode)
    policy.training = mode


@contextmanager
def frozen(network: nn.Module) -> Iterator[None]:
    """``network``'s weights take no gradient inside (a loss that reads the critics must not train them)."""
    network.requires_grad_(False)
    try:
        yield
    finally:
        network.requires_grad_(True)


def soft_update(policy: nn.Module, tau: float, build: Callable[[], SoftUpdate]) -> None:
    """Polyak-update the policy's target networks by ``tau``; ``build()`` lists them (once per policy)."""
    update = policy.__dict__.get("_sb3_aen_soft_update")
    if update is None:
        update = policy.__dict__["_sb3_aen_soft_update"] = build()
    update(tau)


class FastUpdateMixin:
    """Goes in front of an SB3 off-policy algorithm: its optimizers run Adam's multi-tensor implementation, and
    ``_soft_update_targets`` does every polyak update of a step at once (the subclass lists the target
    networks in ``_target_networks``)."""

    policy: Any
    tau: float

    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        super()._update_learning_rate(optimizers)  # type: ignore[misc]
        use_foreach_adam(optimizers if isinstance(optimizers, list) else [optimizers])

    def _target_networks(self) -> SoftUpdate:
        """The learner's (online, target) parameter pairs and batch-norm statistics, as a :class:`SoftUpdate`."""
        raise NotImplementedError

    def _soft_update_targets(self) -> None:
        soft_update(self.policy, self.tau, self._target_networks)
