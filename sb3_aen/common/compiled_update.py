"""The whole TD3-family gradient step as one compiled program (issue 26), opt in with ``compile_update=True``.

Eager PyTorch pays a fixed cost per operation (dispatch, autograd bookkeeping, allocation); at the lift's sizes
(128-unit layers, batch 256, one CPU thread) that is about half of a gradient step, and fewer Python calls cannot
reach it (docs/benchmarks_update.md). SBX gets its 0.4x of SB3's step by running the update as one XLA program;
this module does the same in PyTorch: one gradient step (TD target, critics' loss and gradient, Adam; every
``policy_delay``-th step the actor's and the AEN's losses, gradients, Adam steps and the soft update of every
target network) is a pure function of the learner's tensors, compiled once by ``torch.compile`` (inductor), and
its results copied back into the learner's parameters and optimizer states. So the learner stays an ordinary SB3
model: ``predict``, ``save``, ``load``, an eager ``train`` and a later ``compile_update=False`` all see the same
weights and Adam moments.

The losses are not restated here (issue 41): the step calls the learner's own ``td_target``, ``critic_loss`` and
``_actor_and_aen_loss_terms`` (the methods its eager ``train`` calls) inside one ``torch.func.functional_call``
of all its networks (:class:`Networks`), and differentiates them with ``torch.func.grad``. What this module writes
is the order of one step and Adam (as torch's multi-tensor Adam computes it, per tensor). The SAC family's step
(:mod:`sb3_aen.common.compiled_sac_update`) runs on the same machinery.

What stays outside the program, in the eager order: the replay sample and the target-policy noise (drawn from
torch's RNG right after the sample, as the eager ``td_target`` does), Adam's step counts and bias corrections
(Python floats, as torch computes them), the logger.

Same math, other rounding: inductor fuses element-wise operations (and may contract multiply-adds), so the
weights agree with eager training at float tolerance, not bit for bit; ``benchmarks/check_same_result.py``
and ``tests/test_compiled_update.py`` measure how far. The first two calls compile (about a minute of one core
on the development VM; inductor caches the kernels on disk, so later processes on the same machine start
faster). It needs a C++ compiler (inductor builds its CPU kernels with one).

Covered: ``sb3_aen.TD3``, ``AENTD3`` and ``ITD3`` (``independent=True``) with Adam (no weight decay, amsgrad or
maximize), MLP networks without batch norm, the paper's AEN objective (``aen_objective="q"``) and critics on the
stored estimate (``critic_partner_action="estimate"``), the behaviour-cloning term, either ``actor_view``; AEN-SAC
and AEN-TQC (their module). AEN-CrossQ has none. Anything else is refused by name when the option is set
(:func:`compile_update_problem`).
"""

from __future__ import annotations

import math
import os
import shutil
from typing import Any, NamedTuple, cast

import torch as th
from torch import nn
from torch.func import functional_call, grad

from sb3_aen.common.entropy import ent_coef_loss
from sb3_aen.common.gradient_step import td3_step

NETWORKS = ("critic", "critic_target", "actor", "actor_target", "aen", "aen_target")
OPTIMIZED = ("critic", "actor", "aen")


class CompileUpdateUnavailable(RuntimeError, ValueError):
    """``compile_update=True`` where torch.compile cannot build its kernels. A RuntimeError (what it always was) and a
    ValueError (bad input: the command line prints it as one line, not a traceback)."""


def compile_update_problem(model: Any) -> str | None:
    """Why ``model``'s configuration is outside the compiled step (``None``: it is covered)."""
    if getattr(model, "aen", None) is not None:
        if getattr(model, "aen_objective", "q") != "q":
            return f"aen_objective={model.aen_objective!r} (the compiled step covers the paper's 'q')"
        if getattr(model, "critic_partner_action", "estimate") != "estimate":
            return f"critic_partner_action={model.critic_partner_action!r} (the compiled step covers 'estimate')"
    if getattr(getattr(model, "policy", None), "critic_layer_norm", False):
        return "critic_layer_norm=True (the compiled step is checked against eager for plain MLP critics only)"
    policy = getattr(model, "policy", None)
    # running statistics: torch's BatchNorm keeps running_mean, sb3-contrib's BatchRenorm ra_mean
    if policy is not None and any(hasattr(m, "running_mean") or hasattr(m, "ra_mean") for m in policy.modules()):
        return ("batch-normalised networks (AEN-CrossQ's Batch Renorm: its running statistics change inside the "
                "critics' forward, which the functional step cannot carry)")
    for key in ("critic_batch_norm_stats", "actor_batch_norm_stats", "batch_norm_stats"):
        if getattr(model, key, None):
            return "batch-normalised networks"
    if getattr(model, "use_sde", False):
        return "use_sde=True (the compiled step draws the SAC family's Gaussian noise itself)"
    return _optimizer_problem(model)


def refuse_uncovered(model: Any) -> None:
    """ValueError naming what of ``model``'s configuration the compiled step does not cover."""
    problem = compile_update_problem(model)
    if problem is not None:
        raise ValueError(f"compile_update=True does not cover {problem}; use compile_update=False")


def optimizers_of(model: Any) -> dict[str, th.optim.Optimizer]:
    """The learner's optimizers by what they train (``ent_coef``: the SAC family's learned temperature)."""
    out = {key: getattr(model, key).optimizer for key in OPTIMIZED if getattr(model, key, None) is not None}
    if getattr(model, "ent_coef_optimizer", None) is not None:
        out["ent_coef"] = model.ent_coef_optimizer
    return out


def _optimizer_problem(model: Any) -> str | None:
    for key, optimizer in optimizers_of(model).items():
        if type(optimizer) is not th.optim.Adam:
            return f"{key} optimizer {type(optimizer).__name__} (the compiled step writes out Adam)"
        for group in optimizer.param_groups:
            for option in ("weight_decay", "amsgrad", "maximize", "capturable", "differentiable"):
                if group.get(option):
                    return f"Adam with {option}={group[option]!r} in the {key} optimizer"
    return None


def compiler_problem() -> str | None:
    """Why torch.compile cannot build CPU kernels here (``None``: a C++ compiler is on the PATH and inductor's cache
    folder, ``TORCHINDUCTOR_CACHE_DIR`` where set, is usable)."""
    if not any(shutil.which(name) for name in ("g++", "c++", "clang++")) and not (
            os.environ.get("CXX") and shutil.which(os.environ["CXX"])):
        return "no C++ compiler (g++, c++ or clang++) on the PATH: torch.compile's inductor builds its CPU kernels with one"
    return inductor_cache_problem()


def inductor_cache_problem() -> str | None:
    """Why ``TORCHINDUCTOR_CACHE_DIR`` cannot hold inductor's kernels (``None``: unset, or a folder that is or can
    be made writable). A file there used to surface mid-training as ``[Errno 17] File exists``, naming no variable."""
    value = os.environ.get("TORCHINDUCTOR_CACHE_DIR")
    if not value:
        return None
    path = os.path.abspath(value)
    existing = path
    while not os.path.exists(existing):  # the nearest folder that exists: inductor makes the rest
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        return f"TORCHINDUCTOR_CACHE_DIR={value} is not a folder ({existing} is a file)"
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"TORCHINDUCTOR_CACHE_DIR={value} is not writable ({existing})"
    return None


class StepConfig(NamedTuple):
    """Everything of a learner the step reads that is not a tensor nor read by the learner's own loss methods."""

    tau: float
    adam: tuple[tuple[str, float, float, float], ...]  # (network, beta1, beta2, eps) per optimizer
    names: tuple[tuple[str, tuple[str, ...]], ...]  # (network, its parameter names)


class Networks(nn.Module):
    """All the learner's networks under one module whose ``forward(fn, *args)`` is ``fn(*args)``.

    ``functional_call(networks, weights, (fn, *args))`` runs ``fn`` (a learner's loss method) with ``weights`` in
    every network ``fn`` reads: the networks registered here are the learner's own module objects. So the step
    below restates no loss: it calls the methods the eager ``train`` calls.
    """

    def __init__(self, nets: dict[str, nn.Module]) -> None:
        super().__init__()
        for key, net in nets.items():
            self.add_module(key, net)

    def forward(self, fn: Any, *args: Any) -> Any:
        return fn(*args)


def network_weights(config: Any, s: dict[str, list[th.Tensor]], **replaced: list[th.Tensor]) -> dict[str, th.Tensor]:
    """functional_call's dict of every network's weights: the state's, with the tensor sets in ``replaced``."""
    return {f"{key}.{name}": tensor for key, names in config.names if key != "ent_coef"
            for name, tensor in zip(names, replaced.get(key, s[key]), strict=True)}


def _adam(config: Any, key: str, params, grads, m, v, scalars):
    """torch's multi-tensor Adam without weight decay, per tensor: lerp; mul, addcmul; sqrt, div, add eps; addcdiv."""
    _, beta1, beta2, eps = next(entry for entry in config.adam if entry[0] == key)
    neg_step_size, bc2_sqrt = scalars[0], scalars[1]
    new_p, new_m, new_v = [], [], []
    for p, g, mi, vi in zip(params, grads, m, v, strict=True):
        mi = mi.lerp(g, 1 - beta1)
        vi = th.addcmul(vi * beta2, g, g, value=1 - beta2)
        denom = vi.sqrt() / bc2_sqrt + eps
        new_p.append(p + neg_step_size * (mi / denom))
        new_m.append(mi)
        new_v.append(vi)
    return new_p, new_m, new_v


class FunctionalOps:
    """The verbs of a step (:mod:`sb3_aen.common.gradient_step`) on the gathered tensors ``s``: each loss is the
    learner's method run by ``functional_call`` on the current weights, its gradient ``torch.func.grad``'s, its
    optimizer step :func:`_adam`; the new values are kept aside and copied into ``s`` at the end (:meth:`write_back`:
    in the compiled program, mutations of its inputs)."""

    def __init__(self, nets: Networks, config: Any, s: dict[str, list[th.Tensor]], scalars: dict[str, th.Tensor],
                 fixed_ent_coef: th.Tensor | None = None) -> None:
        self.nets, self.config, self.s, self.scalars = nets, config, s, scalars
        self.fixed_ent_coef = fixed_ent_coef
        self.new: dict[str, list[th.Tensor]] = {}

    def _state(self, key: str) -> list[th.Tensor]:
        return self.new.get(key, self.s[key])

    def _weights(self, **replaced: list[th.Tensor]) -> dict[str, th.Tensor]:
        return network_weights(self.config, {**self.s, **self.new}, **replaced)

    def evaluate(self, fn: Any, *args: Any) -> Any:
        return functional_call(self.nets, self._weights(), (fn, *args))

    def minimize(self, keys: tuple[str, ...], fn: Any, *args: Any, freeze_critic: bool = False) -> tuple[Any, ...]:
        """One Adam step of the networks ``keys`` (those the learner has) on the sum of ``fn``'s losses. The other
        networks' weights are constants here, so ``freeze_critic`` needs nothing."""
        keys = tuple(key for key in keys if key in self.s)
        absent: list[int] = []  # which losses fn returned as None (grad's aux output takes tensors only)

        def loss(params: tuple[list[th.Tensor], ...]) -> tuple[th.Tensor, tuple[th.Tensor, ...]]:
            out = functional_call(self.nets, self._weights(**dict(zip(keys, params, strict=True))), (fn, *args))
            losses = out if isinstance(out, tuple) else (out,)
            absent.extend(k for k, value in enumerate(losses) if value is None)
            total = losses[0] if len(losses) == 1 or losses[1] is None else losses[0] + losses[1]
            return total, tuple(value for value in losses if value is not None)

        grads, present = grad(loss, has_aux=True)(tuple(self._state(key) for key in keys))
        for k, key in enumerate(keys):
            self._adam(key, grads[k])
        values = iter(present)
        return tuple(None if k in absent else next(values) for k in range(len(present) + len(absent)))

    def _adam(self, key: str, grads: list[th.Tensor]) -> None:
        self.new[key], self.new[key + "_m"], self.new[key + "_v"] = _adam(
            self.config, key, self._state(key), grads, self._state(key + "_m"), self._state(key + "_v"),
            self.scalars[key])

    def ent_coef(self) -> th.Tensor:
        return th.exp(self._state("ent_coef")[0]) if "ent_coef" in self.s else self.fixed_ent_coef  # type: ignore[return-value]

    def minimize_ent_coef(self, log_prob: th.Tensor) -> th.Tensor | None:
        if "ent_coef" not in self.s:
            return None

        def loss(params: list[th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
            value = ent_coef_loss(params[0], log_prob, self.config.target_entropy)
            return value, value

        grads, value = grad(loss, has_aux=True)(self._state("ent_coef"))
        self._adam("ent_coef", grads)
        return value

    def soft_update(self) -> None:
        """SB3's polyak update of every target the learner has, per tensor: target.mul_(1 - tau); .add_(online, tau)."""
        tau = self.config.tau
        for key in ("critic", "actor", "aen"):
            if key + "_target" in self.s:
                self.new[key + "_target"] = [th.add(t * (1 - tau), o, alpha=tau)
                                             for t, o in zip(self._state(key + "_target"), self._state(key), strict=True)]

    def write_back(self) -> None:
        for key, values in self.new.items():
            for tensor, value in zip(self.s[key], values, strict=True):
                tensor.copy_(value)


def _apply(model, nets, config, s, inputs, scalars, flag: bool) -> list[th.Tensor | None]:
    """One TD3-family step (:func:`~sb3_aen.common.gradient_step.td3_step`) on ``s``, written into it."""
    batch, noise = inputs
    ops = FunctionalOps(nets, config, s, scalars)
    losses = td3_step(model, ops, batch, noise, flag)  # flag: a delayed step (actor, AEN, targets)
    ops.write_back()
    return losses


_programs: dict[Any, Any] = {}


def _compiled(step: Any = None) -> Any:
    """The one compiled program of ``step`` (default: the TD3 family's ``_apply``) in this process, built on first
    use: importing sb3_aen compiles nothing."""
    step = _apply if step is None else step
    if step not in _programs:
        _programs[step] = th.compile(step, fullgraph=True, dynamic=False)
    return _programs[step]


class CompiledTD3Update:
    """``model.train(gradient_steps, batch_size)`` for a TD3-family learner, each step one call of a pure function.

    The step is :func:`~sb3_aen.common.gradient_step.td3_step` on :class:`FunctionalOps`. The machinery (the
    learner's tensors gathered once, Adam's scalars outside the program, the results copied back) is shared with
    the SAC family's step (:mod:`sb3_aen.common.compiled_sac_update`), which overrides what a step reads:
    ``networks``, ``state_keys``, :meth:`config`, :meth:`_begin_step`, :meth:`_inputs` and the program.

    :param model: ``sb3_aen.TD3``, ``AENTD3`` or ``ITD3`` (see the module's "Covered").
    :param compiled: ``False`` runs the same pure function eagerly (the control the tests compare with eager
        training; slower than the normal ``train``).
    """

    networks: tuple[str, ...] = NETWORKS  # the learner's modules the step reads
    #: the losses (and values) a step returns, in order, with the logger's name for each
    outputs: tuple[tuple[str, str], ...] = (("critic", "critic_loss"), ("actor", "actor_loss"), ("aen", "aen_loss"))

    def __init__(self, model: Any, compiled: bool = True) -> None:
        refuse_uncovered(model)
        self.model = model
        self.compiled = compiled
        self.critic = model.critic
        self.optimizers = optimizers_of(model)
        keys = [key for key in self.networks if getattr(model, key, None) is not None]
        self.nets: dict[str, nn.Module] = {key: getattr(model, key) for key in keys}
        self.modules = Networks(self.nets)
        self.run = _compiled(self.program) if compiled else self.program
        self._names = tuple((key, tuple(n for n, _ in net.named_parameters())) for key, net in self.nets.items())
        self._cache: tuple[Any, ...] | None = None

    # -- what one step is (the SAC family's step overrides these) -------------------------------------------------
    program = staticmethod(_apply)  # the step's pure function (compiled, or run as is with compiled=False)

    def _parameters(self, key: str) -> list[th.Tensor]:
        """The tensors of ``key``: a network's parameters (the SAC family adds its temperature)."""
        return list(self.nets[key].parameters())

    def _first_parameter(self, key: str) -> th.Tensor:
        """The first tensor of ``key`` (checked every step: without walking the whole network)."""
        return next(self.nets[key].parameters())

    @property
    def state_keys(self) -> list[str]:
        return list(self.nets)

    def config(self) -> StepConfig:
        m = self.model
        return StepConfig(tau=float(m.tau), adam=self._adam_config(), names=self._names)

    def _adam_config(self) -> tuple[tuple[str, float, float, float], ...]:
        """(key, beta1, beta2, eps) per optimizer."""
        return cast(tuple[tuple[str, float, float, float], ...],  # betas: Adam's (beta1, beta2)
                    tuple((key, *map(float, opt.param_groups[0]["betas"]), float(opt.param_groups[0]["eps"]))
                          for key, opt in self.optimizers.items()))

    def _begin_step(self, index: int) -> bool:
        """Before step ``index`` of this call: count it, and say whether it is a delayed one (actor, AEN, targets)."""
        self.model._n_updates += 1
        return self.model._n_updates % self.model.policy_delay == 0

    def _end_train(self, gradient_steps: int) -> None:
        """After the steps (the SAC family counts its updates here, as SB3's SAC does)."""

    def _inputs(self, sample: Any) -> tuple[Any, ...]:
        """The step's inputs: the replay sample and the target-policy noise, drawn right after the sample as the
        eager ``td_target`` draws it."""
        return sample, sample.actions.clone().normal_(0, self.model.target_policy_noise)

    def _optimized(self, delayed: bool) -> tuple[str, ...]:
        return ("critic", "actor", "aen") if delayed else ("critic",)

    def _step_args(self, config: Any, state: dict, batch: tuple, scalars: dict, flag: bool) -> tuple[Any, ...]:
        return (self.model, self.modules, config, state, batch, scalars, flag)

    # -- the model's tensors ---------------------------------------------------------------------------------
    def _optimizer_state(self, key: str) -> tuple[list[th.Tensor], list[th.Tensor], list[th.Tensor], dict]:
        """(exp_avg, exp_avg_sq, step) per parameter of ``key``'s Adam, created as a fresh torch Adam does."""
        optimizer = self.optimizers[key]
        params = [p for group in optimizer.param_groups for p in group["params"]]
        for p in params:
            state = optimizer.state[p]
            if not state:
                state["step"] = th.tensor(0.0)
                state["exp_avg"] = th.zeros_like(p, memory_format=th.preserve_format)
                state["exp_avg_sq"] = th.zeros_like(p, memory_format=th.preserve_format)
        states = [optimizer.state[p] for p in params]
        return [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states], [s["step"] for s in states], \
            optimizer.param_groups[0]

    def _identity(self) -> list[Any]:
        """What must not have changed for the gathered tensors to be the model's: each tensor set's first tensor
        (the object and its storage) and each optimizer's first moment tensors (``load_state_dict`` replaces them)."""
        out: list[Any] = []
        for key in self.state_keys:
            first = self._first_parameter(key)
            out += [first, first.data_ptr()]
        for optimizer in self.optimizers.values():
            state = optimizer.state.get(optimizer.param_groups[0]["params"][0], {})
            out += [state.get("exp_avg"), state.get("exp_avg_sq"), state.get("step")]
        return out

    def _tensors(self) -> tuple[dict[str, list[th.Tensor]], dict[str, tuple[list[th.Tensor], dict]]]:
        """The tensors the step reads and writes (detached aliases of the parameters, Adam's moments), gathered
        again whenever ``load_state_dict`` or ``set_parameters`` replaced some (cheap to check, not to gather)."""
        self.optimizers = optimizers_of(self.model)  # load() gives the SAC family a new temperature optimizer
        identity = self._identity()
        if self._cache is not None and len(identity) == len(self._cache[0]) and all(
                a is b if not isinstance(a, int) else a == b for a, b in zip(identity, self._cache[0], strict=True)):
            return self._cache[1], self._cache[2]
        state, adam = self._gather()
        self._cache = (self._identity(), state, adam)
        return state, adam

    def _gather(self) -> tuple[dict[str, list[th.Tensor]], dict[str, tuple[list[th.Tensor], dict]]]:
        state = {key: [p.detach() for p in self._parameters(key)] for key in self.state_keys}
        adam: dict[str, tuple[list[th.Tensor], dict]] = {}
        for key in self.optimizers:
            m, v, steps, group = self._optimizer_state(key)
            state[key + "_m"], state[key + "_v"] = m, v
            adam[key] = (steps, group)
        return state, adam

    @staticmethod
    def _adam_scalars(steps: list[th.Tensor], group: dict) -> th.Tensor:
        """Advance Adam's step counts; (-lr / bias_correction1, sqrt(bias_correction2)) in Python floats, as torch's
        Adam computes them, passed as a tensor so a new step count never recompiles."""
        th._foreach_add_(steps, 1.0)
        step = float(steps[0])
        beta1, beta2 = group["betas"]
        return th.tensor([-group["lr"] / (1 - beta1**step), math.sqrt(1 - beta2**step)])

    # -- SB3's train --------------------------------------------------------------------------------------------
    def train(self, gradient_steps: int, batch_size: int) -> dict[str, list[float]]:
        """``gradient_steps`` steps; returns each output per step (``critic``, ``actor``, ``aen``, ...) for the logger."""
        model = self.model
        config = self.config()
        state, adam = self._tensors()
        losses: dict[str, list[th.Tensor]] = {key: [] for key, _ in self.outputs}
        with th.no_grad():
            for index in range(gradient_steps):
                flag = self._begin_step(index)
                batch = self._inputs(model.replay_buffer.sample(batch_size, env=model._vec_normalize_env))
                scalars = {key: self._adam_scalars(*adam[key]) for key in self._optimized(flag) if key in adam}
                values = self.run(*self._step_args(config, state, batch, scalars, flag))
                for (key, _), value in zip(self.outputs, values, strict=False):
                    if value is not None:  # e.g. no AEN loss in the independent ablation
                        losses[key].append(value)
        self._end_train(gradient_steps)
        return {key: [float(v) for v in values] for key, values in losses.items()}


def compiled_update_for(model: Any) -> CompiledTD3Update:
    """The compiled step of ``model``'s family: the SAC family's (a learner with a temperature) or the TD3 family's."""
    if hasattr(model, "target_entropy"):  # SAC, TQC: alpha
        # cycle: the SAC family's step builds on this module's machinery
        from sb3_aen.common.compiled_sac_update import CompiledSACUpdate

        return CompiledSACUpdate(model)
    return CompiledTD3Update(model)


class CompiledUpdateMixin:
    """``compile_update``: a learner option (saved in the zip; older zips load it as ``False``) that runs ``train``
    through :class:`CompiledTD3Update`. The learner's ``train`` calls :meth:`_compiled_train` when it is on."""

    compile_update: bool = False

    def _set_compile_update(self, compile_update: bool) -> None:
        if not isinstance(compile_update, bool):
            raise TypeError(f"compile_update must be True or False, got {compile_update!r}")
        self.compile_update = compile_update
        if compile_update:
            problem = compiler_problem()
            if problem is not None:
                raise CompileUpdateUnavailable(f"compile_update=True: {problem}; use compile_update=False")

    def _setup_compiled_update_check(self) -> None:
        """After ``_setup_model``: refuse a configuration the compiled step does not cover, up front."""
        if self.compile_update:
            refuse_uncovered(self)

    def _compiled_train(self, gradient_steps: int, batch_size: int, optimizers: list[th.optim.Optimizer]) -> None:
        self.policy.set_training_mode(True)  # type: ignore[attr-defined]
        self._update_learning_rate(optimizers)  # type: ignore[attr-defined]
        update = self.__dict__.get("_compiled_update")
        if update is None or update.model is not self or update.compiled is not True or \
                update.critic is not self.critic:  # type: ignore[attr-defined]
            problem = compiler_problem()
            if problem is not None:
                raise CompileUpdateUnavailable(f"compile_update=True: {problem}; set compile_update=False to train eagerly")
            update = self.__dict__["_compiled_update"] = compiled_update_for(self)
        losses = update.train(gradient_steps, batch_size)
        logger = self.logger  # type: ignore[attr-defined]
        logger.record("train/n_updates", self._n_updates, exclude="tensorboard")  # type: ignore[attr-defined]
        for key, name in update.outputs:  # none at gradient_steps=0
            if losses[key]:
                logger.record(f"train/{name}", float(sum(losses[key]) / len(losses[key])))

    def _excluded_save_params(self) -> list[str]:
        # off (the default), the option stays out of the zip, so zips are byte for byte what they were before it
        # existed; loading one gives the class default, False
        off = [] if self.compile_update else ["compile_update"]
        return [*super()._excluded_save_params(), "_compiled_update", *off]  # type: ignore[misc]
