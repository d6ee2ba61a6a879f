"""Warm-up and initialisation options for exploration-limited tasks (the AEN algorithms and our TD3 use them).

On the two-arm lift, SB3's default warm-up (uniform-random actions over the whole action box) breaks the
2 cm safety limit within ~40 steps, so the buffer never shows what a long episode looks like; and an actor
whose tanh saturates at start sends the same extreme action from every state. These options change only
that; with their defaults the algorithms behave exactly like SB3's.

``actor_bc_weight`` keeps the actor near the actions in its replay buffer (TD3+BC's regulariser, Fujimoto and
Gu 2021): on the lift, each time the critic over-values an action direction the buffer has not tried, an
unregularised actor goes there and the episode ends within a few steps.

A fourth, ``warmup_policy``, is an attribute rather than a constructor argument because it is code (a
controller built on the env, e.g. :func:`sb3_aen.envs.two_arm_lift.scripted.scripted_warmup_policy`), not
a hyperparameter: it is never saved, and it only acts before ``learning_starts``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch as th
from stable_baselines3.common.noise import ActionNoise



def actor_objective(q1: th.Tensor, actions: th.Tensor, buffer_actions: th.Tensor, bc_weight: float | None) -> th.Tensor:
    """-mean Q_1(x, pi(x)); with a behaviour-cloning weight, TD3+BC's -mean Q_1 / mean |Q_1| + w MSE(pi(x), a)."""
    if not bc_weight:
        return -q1.mean()
    scale = q1.abs().mean().detach().clamp_min(1e-6)
    return -q1.mean() / scale + bc_weight * th.nn.functional.mse_loss(actions, buffer_actions)


class ExplorationOptionsMixin:
    """Adds ``warmup_action_std``, ``actor_init_scale`` and ``actor_bc_weight`` to an SB3 off-policy algorithm.

    - ``warmup_action_std``: before ``learning_starts``, draw actions from N(0, std) in the rescaled [-1, 1]
      action space (clipped) instead of uniformly; ``None`` keeps SB3's uniform warm-up.
    - ``actor_init_scale``: multiply the actor's (and its target's) last layer by this factor at
      construction, so the first policy acts near zero; ``None`` keeps PyTorch's initialisation.
    - ``actor_bc_weight``: the actor's loss becomes ``-Q_1(x, pi(x)) / mean|Q_1| + weight * MSE(pi(x), a)``
      with ``a`` the buffer's actions (rescaled units); dividing by the batch's mean |Q_1| (no gradient) makes
      the weight independent of the reward scale, as in TD3+BC. ``None`` (or 0) keeps TD3's ``-Q_1``.
    - ``warmup_policy`` (attribute, default ``None``): a behaviour policy for the warm-up, ``obs batch ->
      action batch`` in the env's units, read on the model's own observation; the warm-up action is then
      that action plus N(0, ``warmup_action_std``) in the rescaled space (no noise when the std is ``None``).
      If it has a ``reset()`` method, that is called before the first action of every episode (a scripted
      controller that records the episode's start pose needs it when starts differ).

    Transitions whose ``info`` says ``sim_unstable`` (the two-arm lift's simulation diverged in that step)
    are never stored: the episode ends there and the learner goes on from the next reset
    (``n_unstable_dropped`` counts them).
    """

    warmup_action_std: float | None
    actor_init_scale: float | None
    actor_bc_weight: float | None = None
    warmup_policy: Callable[[np.ndarray], np.ndarray] | None = None
    n_unstable_dropped: int = 0
    _warmup_episode_start: bool = True

    def _set_exploration_options(
        self, warmup_action_std: float | None, actor_init_scale: float | None, actor_bc_weight: float | None = None
    ) -> None:
        if warmup_action_std is not None and not warmup_action_std > 0:
            raise ValueError(f"warmup_action_std must be > 0 (or None for uniform warm-up), got {warmup_action_std}")
        if actor_init_scale is not None and not actor_init_scale > 0:
            raise ValueError(f"actor_init_scale must be > 0 (or None), got {actor_init_scale}")
        if actor_bc_weight is not None and not (np.isfinite(actor_bc_weight) and actor_bc_weight >= 0):
            raise ValueError(f"actor_bc_weight must be a finite number >= 0 (or None), got {actor_bc_weight}")
        self.warmup_action_std = warmup_action_std
        self.actor_init_scale = actor_init_scale
        self.actor_bc_weight = float(actor_bc_weight) if actor_bc_weight else None

    def _actor_objective(self, q1: th.Tensor, actions: th.Tensor, buffer_actions: th.Tensor) -> th.Tensor:
        """The actor's loss from Q_1(x, pi(x)) (``q1``), with the behaviour-cloning term when it is on."""
        return actor_objective(q1, actions, buffer_actions, self.actor_bc_weight)

    def _apply_actor_init_scale(self) -> None:
        scale = getattr(self, "actor_init_scale", None)
        if scale is None or getattr(self, "_actor_init_scaled", False):
            return
        with th.no_grad():
            # TD3's mu is an MLP ending in tanh, SAC's the mean's Linear layer: scale the last Linear of either
            mu = self.policy.actor.mu  # type: ignore[attr-defined]
            last = [m for m in mu.modules() if isinstance(m, th.nn.Linear)][-1]
            last.weight.mul_(scale)
            last.bias.mul_(scale)
        actor_target = getattr(self.policy, "actor_target", None)  # type: ignore[attr-defined]  # SAC has none
        if actor_target is not None:
            actor_target.load_state_dict(self.policy.actor.state_dict())  # type: ignore[attr-defined]
        # Saved with the model, so a loaded model is not scaled a second time.
        self._actor_init_scaled = True

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        std = getattr(self, "warmup_action_std", None)
        behaviour = self.warmup_policy
        if (std is None and behaviour is None) or self.num_timesteps >= learning_starts:  # type: ignore[attr-defined]
            return super()._sample_action(learning_starts, action_noise, n_envs)  # type: ignore[misc]
        shape = (n_envs, *self.action_space.shape)  # type: ignore[attr-defined]
        centre = np.zeros(shape, dtype=np.float32)
        if behaviour is not None:
            if self._warmup_episode_start and hasattr(behaviour, "reset"):
                behaviour.reset()  # type: ignore[attr-defined]
            self._warmup_episode_start = False
            proposed = np.asarray(behaviour(self._last_obs), dtype=np.float32)  # type: ignore[attr-defined]
            if proposed.size != centre.size:
                raise ValueError(f"warmup_policy returned {proposed.shape} actions; expected {shape}")
            centre = self.policy.scale_action(proposed.reshape(shape))  # type: ignore[attr-defined]
        # np.random is what SB3 seeds (set_random_seed), so the warm-up is reproducible for a seed.
        noise = np.random.normal(0.0, std, size=shape) if std is not None else 0.0
        buffer_action = np.clip(centre + noise, -1.0, 1.0).astype(np.float32)
        return self.policy.unscale_action(buffer_action), buffer_action  # type: ignore[attr-defined]

    def _setup_learn(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        self._warmup_episode_start = True  # learn() resets the env (or resumes at an episode boundary)
        return super()._setup_learn(*args, **kwargs)  # type: ignore[misc]

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:  # type: ignore[no-untyped-def]
        if np.any(dones):
            self._warmup_episode_start = True
        if any(info.get("sim_unstable") for info in infos):
            # a diverged simulation step is no transition of the task: SB3's bookkeeping goes on, the buffer
            # does not see it (with several envs the whole step is dropped; divergence is rare)
            self.n_unstable_dropped += 1
            discard = getattr(replay_buffer, "discard_staged", None)
            if discard is not None:
                discard()
            self._last_obs = new_obs  # type: ignore[attr-defined]
            if self._vec_normalize_env is not None:  # type: ignore[attr-defined]
                self._last_original_obs = self._vec_normalize_env.get_original_obs()  # type: ignore[attr-defined]
            else:
                self._last_original_obs = new_obs  # type: ignore[attr-defined]
            return
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)  # type: ignore[misc]

    def _excluded_save_params(self) -> list[str]:
        # code bound to a live env: never pickled into the zip (a loaded model warms up without it)
        return [*super()._excluded_save_params(), "warmup_policy"]  # type: ignore[misc]
