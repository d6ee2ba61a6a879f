"""Replay buffer that also stores a^o, the AEN's estimate of the partners' actions at collection time."""

from __future__ import annotations

from typing import Any, NamedTuple, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize


class AENReplayBufferSamples(NamedTuple):
    """SB3's ``ReplayBufferSamples`` plus ``partner_actions`` (a^o, in the partners' [-1, 1] units)."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    partner_actions: th.Tensor
    discounts: th.Tensor | None = None
    # x'[idx] - x[idx] of the raw (never normalized) observations, for the observed partner action;
    # None unless the algorithm set the buffer's ``observed_state_indices``.
    partner_state_change: th.Tensor | None = None


class AENReplayBuffer(ReplayBuffer):
    """Transitions (x, a^i, a^o, r, x', done), as in Algorithm 1 of the paper.

    a^o is whatever the AEN estimated when the transition was collected (not the true partner action,
    which the agent never sees). SB3's collection loop calls ``add`` with a fixed signature, so the
    algorithm hands a^o over first with :meth:`stage_partner_actions`, or passes ``partner_actions=``.

    :param partner_action_dim: size of a^o (the partners' actions, concatenated).
    :param n_steps: > 1 samples n-step returns, as SB3's ``NStepReplayBuffer`` does (same arithmetic, tested
        against it): the discounted rewards up to the first episode end within n steps, x' at that step, and
        ``discounts`` = gamma^k. a^o and the partners' observed state change stay those of step t (they are
        what the critic and the AEN read at x_t, not part of the return).
    :param gamma: the discount of the n-step returns (the algorithm's gamma).
    Other parameters as in :class:`stable_baselines3.common.buffers.ReplayBuffer`.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        partner_action_dim: int = 1,
        n_steps: int = 1,
        gamma: float = 0.99,
    ):
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
        )
        if partner_action_dim < 1:
            raise ValueError(f"AENReplayBuffer: partner_action_dim must be >= 1, got {partner_action_dim}")
        self.partner_action_dim = int(partner_action_dim)
        self.partner_actions = np.zeros((self.buffer_size, self.n_envs, self.partner_action_dim), dtype=np.float32)
        self._staged: np.ndarray | None = None
        self.observed_state_indices: np.ndarray | None = None
        if n_steps < 1:
            raise ValueError(f"AENReplayBuffer: n_steps must be >= 1, got {n_steps}")
        if n_steps > 1 and optimize_memory_usage:
            raise ValueError("AENReplayBuffer: n_steps > 1 needs optimize_memory_usage=False")
        self.n_steps = int(n_steps)
        self.gamma = float(gamma)

    def stage_partner_actions(self, partner_actions: np.ndarray) -> None:
        """Hold a^o for the next :meth:`add` (one row per env)."""
        self._staged = np.asarray(partner_actions, dtype=np.float32).reshape(self.n_envs, self.partner_action_dim)

    def discard_staged(self) -> None:
        """Forget a staged a^o whose transition is not stored (a dropped, diverged step)."""
        self._staged = None

    def add(  # type: ignore[override]
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
        partner_actions: np.ndarray | None = None,
    ) -> None:
        if partner_actions is None:
            if self._staged is None:
                raise RuntimeError(
                    "AENReplayBuffer.add needs a^o: pass partner_actions= or call stage_partner_actions() first"
                )
            partner_actions = self._staged
        self.partner_actions[self.pos] = np.asarray(partner_actions, dtype=np.float32).reshape(
            self.n_envs, self.partner_action_dim
        )
        self._staged = None
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> AENReplayBufferSamples:  # type: ignore[override]
        # Same as SB3's, but the env index drawn for each row must also pick that row's a^o.
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        if getattr(self, "n_steps", 1) > 1:  # absent from buffers pickled before it existed
            return self._n_step_samples(batch_inds, env_indices, env)
        if env is None:
            return self._gather(batch_inds, env_indices)
        obs = self.observations[batch_inds, env_indices, :]
        if self.optimize_memory_usage:
            next_obs = self.observations[(batch_inds + 1) % self.buffer_size, env_indices, :]
        else:
            next_obs = self.next_observations[batch_inds, env_indices, :]
        data = (  # a flat buffer: _normalize_obs gives arrays (dicts are DictReplayBuffer's)
            cast(np.ndarray, self._normalize_obs(obs, env)),
            self.actions[batch_inds, env_indices, :],
            cast(np.ndarray, self._normalize_obs(next_obs, env)),
            (self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])).reshape(-1, 1),
            self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env),
            self.partner_actions[batch_inds, env_indices, :],
        )
        samples = AENReplayBufferSamples(*tuple(map(self.to_torch, data)))
        idx = getattr(self, "observed_state_indices", None)  # absent from buffers pickled before it existed
        if idx is None:
            return samples
        # Read from what was stored, before VecNormalize: a normalized difference is scaled by 1/sqrt(var).
        change = next_obs[:, idx] - obs[:, idx]
        return samples._replace(partner_state_change=self.to_torch(change))

    def _n_step_samples(
        self, batch_inds: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None
    ) -> AENReplayBufferSamples:
        """n-step returns (SB3's NStepReplayBuffer arithmetic), with a^o and the state change of step t."""
        n, rows = self.n_steps, env_indices[:, None]
        # The newest row is followed by the oldest (or by nothing yet): end its sequence there, as if cut off.
        newest = self.pos - 1
        saved = self.timeouts[newest].copy()
        self.timeouts[newest] = np.logical_or(saved, np.logical_not(self.dones[newest]))
        try:
            seq = (batch_inds[:, None] + np.arange(n)[None, :]) % self.buffer_size  # (batch, n)
            ends = np.logical_or(self.dones[seq, rows], self.timeouts[seq, rows])
            last = np.where(ends.any(axis=1), ends.argmax(axis=1), n - 1)  # the first end within n steps, else n-1
            summed = np.arange(n)[None, :] <= last[:, None]
            rewards = self._normalize_reward(self.rewards[seq, rows], env)
            returns = (rewards * self.gamma ** np.arange(n, dtype=np.float32)[None, :] * summed).sum(axis=1, keepdims=True)
            discounts = self.gamma ** summed.sum(axis=1, keepdims=True).astype(np.float32)  # float32, as SB3
            final = (batch_inds + last) % self.buffer_size
            dones = self.dones[final, env_indices] * (1.0 - self.timeouts[final, env_indices])
        finally:
            self.timeouts[newest] = saved
        raw_obs = self.observations[batch_inds, env_indices, :]
        one_step_next = self.next_observations[batch_inds, env_indices, :]
        samples = AENReplayBufferSamples(
            observations=self.to_torch(cast(np.ndarray, self._normalize_obs(raw_obs, env))),
            actions=self.to_torch(self.actions[batch_inds, env_indices, :]),
            next_observations=self.to_torch(
                cast(np.ndarray, self._normalize_obs(self.next_observations[final, env_indices, :], env))),
            dones=self.to_torch(dones.reshape(-1, 1).astype(np.float32)),
            rewards=self.to_torch(returns.astype(np.float32)),
            partner_actions=self.to_torch(self.partner_actions[batch_inds, env_indices, :]),
            discounts=self.to_torch(discounts),
        )
        idx = getattr(self, "observed_state_indices", None)
        if idx is None:
            return samples
        return samples._replace(partner_state_change=self.to_torch(one_step_next[:, idx] - raw_obs[:, idx]))

    def _gather(self, batch_inds: np.ndarray, env_indices: np.ndarray) -> AENReplayBufferSamples:
        """The rows of a minibatch without VecNormalize: the values of the path above, copied once.

        Each stored array is read as (buffer_size * n_envs, ...) rows and the batch's rows are taken with one
        ``np.take`` (one copy, which ``torch.from_numpy`` then shares): no two-index fancy indexing, no second
        copy in ``to_torch``.
        """
        rows = batch_inds * self.n_envs + env_indices
        if self.optimize_memory_usage:
            next_rows = ((batch_inds + 1) % self.buffer_size) * self.n_envs + env_indices
            next_source = self.observations
        else:
            next_rows, next_source = rows, self.next_observations

        def pick(array: np.ndarray, which: np.ndarray = rows) -> th.Tensor:
            taken = array.reshape(self.buffer_size * self.n_envs, -1).take(which, axis=0)
            return th.from_numpy(taken).to(self.device)

        obs, next_obs = pick(self.observations), pick(next_source, next_rows)
        samples = AENReplayBufferSamples(
            observations=obs,
            actions=pick(self.actions),
            next_observations=next_obs,
            dones=pick(self.dones) * (1 - pick(self.timeouts)),
            rewards=pick(self.rewards),
            partner_actions=pick(self.partner_actions),
        )
        idx = getattr(self, "observed_state_indices", None)  # absent from buffers pickled before it existed
        if idx is None:
            return samples
        columns = th.as_tensor(idx, device=obs.device)
        return samples._replace(partner_state_change=next_obs.index_select(1, columns) - obs.index_select(1, columns))
