"""AEN-TD3: TD3 whose critics value (x, a^i, a^o), with a^o the Action Estimation Network's guess of a^{-i}.

Paper: Luo, Chen, Liu, "Multiagent Reinforcement Learning with Neighbor Action Estimation", section 2 and
Algorithm 1. ``train`` below follows Algorithm 1 line by line.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar, cast

import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.td3.td3 import TD3
from torch.nn import functional as F

from sb3_aen.aen_td3.policies import AENTD3Policy, MlpPolicy
from sb3_aen.common.actor_average import check_rate, sync_average, update_average
from sb3_aen.common.aen_mixin import AENMixin
from sb3_aen.common.buffers import AENReplayBufferSamples
from sb3_aen.common.compiled_update import CompiledUpdateMixin
from sb3_aen.common.exploration import ExplorationOptionsMixin
from sb3_aen.common.fast_update import SoftUpdate, frozen
from sb3_aen.common.gradient_step import EagerOps, td3_step
from sb3_aen.common.layout import ObservationLayout

SelfAENTD3 = TypeVar("SelfAENTD3", bound="AENTD3")


# ignore[misc] below: AENMixin declares replay_buffer as the AENReplayBuffer it builds (SB3: ReplayBuffer | None)
class AENTD3(AENMixin, CompiledUpdateMixin, ExplorationOptionsMixin, TD3):  # type: ignore[misc]
    """AEN-TD3 for one agent of a cooperative team, as an ordinary SB3 off-policy algorithm.

    The agent observes x = (s^i, s^{-i} [, shared]) and acts a^i; it never sees a^{-i}. Its Action
    Estimation Network e(s^{-i}) estimates the partners' actions; the estimate made at collection time is
    stored with each transition and fed to the twin critics Q_j(x, a^i, a^o). The AEN itself (its networks,
    the rollout, the diagnostics hooks, its persistence) comes from :class:`~sb3_aen.common.aen_mixin.AENMixin`;
    this class adds TD3's update (Algorithm 1).

    :param policy: ``"MlpPolicy"`` or an :class:`AENTD3Policy` subclass.
    :param env: the agent's view (a gymnasium env or VecEnv whose observation is x and action is a^i).
    :param observation_layout: :class:`ObservationLayout` or its dict form: which entries of x are s^i,
        s^{-i} and shared features. Saved in the zip.
    :param partner_action_space: gymnasium Box of the partners' actions (concatenated in partner order);
        the AEN's tanh output is scaled to its bounds. Saved in the zip.
    :param independent: ``True`` gives the ITD3 ablation of the paper's comparison: no AEN, critics on
        (x, a^i) only, everything else identical.
    :param aen_objective: how the AEN is trained. ``"q"`` (the paper, default): ascend Q_1(x, a^i, e(s^{-i})).
        ``"observed"``: regress e(s^{-i}) on the partners' action as observed locally from the change of their
        state over the step (see ``partner_action_observation``). ``"q+observed"``: the sum of both losses.
    :param partner_action_observation: for the observed objectives, ``dict(indices=[...], dt=...)``: the
        partners' action is read as (x'[indices] - x[indices]) / dt (e.g. the partner arm's actuated joint
        angles and the control period), clipped to ``partner_action_space``. Saved in the zip.
    :param actor_view: what the actor reads. ``"own"`` (default, the paper's pi(s^i)): s^i only. ``"local"``:
        the agent's whole observation x = (s^i, s^{-i} [, shared]), the partners' state and the shared
        features included (never a partner's action: x has none). Saved in the zip; older zips load as ``"own"``.
    :param critic_partner_action: the a^o the critics learn on. ``"estimate"`` (default, the paper): the AEN's
        estimate stored at collection. ``"observed"`` (beyond the paper): the partners' action read from their
        state change (needs ``partner_action_observation``); the AEN's estimate then enters only the TD target
        and the actor's update.
    :param warmup_action_std: warm-up actions drawn from N(0, std) in the rescaled [-1, 1] space instead of
        SB3's uniform ones (None: uniform). See :mod:`sb3_aen.common.exploration`.
    :param actor_init_scale: scale of the actor's last layer at construction (None: PyTorch's default).
    :param actor_bc_weight: weight of a behaviour-cloning term that keeps the actor near the buffer's actions
        (TD3+BC's regulariser; None: the paper's actor loss). See :mod:`sb3_aen.common.exploration`.
    :param compile_update: run each gradient step as one ``torch.compile``d program (the same math at float
        tolerance, ~0.6x the CPU time of a step; the first steps compile for about a minute; needs a C++
        compiler). Saved in the zip. See :mod:`sb3_aen.common.compiled_update` for what it covers.
    :param actor_average_rate: keep a running average of the actor's weights, moved by this rate after every
        gradient step (e.g. 0.0005: a memory of ~2,000 steps), and act with it whenever actions are
        deterministic (evaluation, ``best/``, export); training is unchanged. None (default): no average.
        See :mod:`sb3_aen.common.actor_average`.
    :param learning_rate: Adam learning rate for actor, AEN and critics (a float or a schedule).
    :param buffer_size: replay buffer size.
    :param learning_starts: steps of uniform-random actions before learning starts.
    :param batch_size: minibatch size N.
    :param tau: soft update rate of all four target networks.
    :param gamma: discount factor.
    :param n_steps: n-step returns for the critics' targets (SB3's ``n_steps``: the discounted sum of up to n
        rewards, bootstrapped from x_{t+n} with gamma^k); a^o and the observed partner action stay one-step.
    :param train_freq: update the model every ``train_freq`` steps (or ``(n, "episode")``).
    :param gradient_steps: critic updates per rollout (-1: as many as env steps collected).
    :param action_noise: exploration noise epsilon ~ N(0, sigma), in the rescaled [-1, 1] action space.
    :param replay_buffer_class: must be :class:`AENReplayBuffer` or a subclass (default).
    :param replay_buffer_kwargs: extra arguments for the replay buffer.
    :param optimize_memory_usage: SB3's memory-efficient buffer variant.
    :param policy_delay: d, the actor and AEN are updated every d-th critic update (paper: 2).
    :param target_policy_noise: sigma~ of the target policy smoothing noise (rescaled units).
    :param target_noise_clip: c, the clipping bound of that noise.
    :param stats_window_size: episodes averaged in the rollout logs.
    :param tensorboard_log: TensorBoard log folder (None: none).
    :param policy_kwargs: extra policy arguments (``net_arch``, ``aen_net_arch``, ...). Paper: 128-unit layers.
    :param verbose: 0 none, 1 info, 2 debug.
    :param seed: random seed.
    :param device: torch device.
    :param _init_setup_model: build the networks now (``load`` passes False).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    INDEPENDENT_LABEL = "ITD3"
    policy: AENTD3Policy

    def __init__(
        self,
        policy: str | type[AENTD3Policy],
        env: GymEnv | str | None,
        observation_layout: ObservationLayout | dict[str, Any] | None = None,
        partner_action_space: spaces.Box | None = None,
        independent: bool = False,
        aen_objective: str = "q",
        partner_action_observation: dict[str, Any] | None = None,
        actor_view: str = "own",
        critic_partner_action: str = "estimate",
        warmup_action_std: float | None = None,
        actor_init_scale: float | None = None,
        actor_bc_weight: float | None = None,
        compile_update: bool = False,
        actor_average_rate: float | None = None,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        n_steps: int = 1,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        policy_delay: int = 2,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        replay_buffer_class = self._aen_replay_buffer_class(replay_buffer_class)
        if policy_delay < 1:
            raise ValueError(f"policy_delay must be >= 1, got {policy_delay}")
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            n_steps=n_steps,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            policy_delay=policy_delay,
            target_policy_noise=target_policy_noise,
            target_noise_clip=target_noise_clip,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self._init_aen(
            observation_layout, partner_action_space, independent, aen_objective, partner_action_observation, actor_view,
            critic_partner_action,
        )
        self._set_exploration_options(warmup_action_std, actor_init_scale, actor_bc_weight)
        self._set_compile_update(compile_update)
        self.actor_average_rate = actor_average_rate  # checked in _setup_model (also what load runs)
        if _init_setup_model:
            self._setup_model()

    # -- setup (the AEN's part is AENMixin._setup_model) ---------------------------------------------
    def _setup_model(self) -> None:
        self.actor_average_rate = check_rate(self.actor_average_rate)
        given = self.policy_kwargs.get("actor_average", self.actor_average_rate is not None)
        if given != (self.actor_average_rate is not None):
            raise ValueError(
                f"policy_kwargs actor_average={given!r} contradicts actor_average_rate={self.actor_average_rate!r}; "
                "set the algorithm's actor_average_rate alone"
            )
        self.policy_kwargs = {**self.policy_kwargs, "actor_average": self.actor_average_rate is not None}
        super()._setup_model()
        self._apply_actor_init_scale()
        sync_average(self.policy.actor_average, self.actor)  # the average starts as the (scaled) actor
        self._setup_compiled_update_check()

    def _update_actor_average(self, gradient_steps: int) -> None:
        if self.actor_average_rate is not None and self.policy.actor_average is not None:
            update_average(self.policy.actor_average, self.actor, self.actor_average_rate, gradient_steps)

    # -- training: Algorithm 1 ------------------------------------------------------------------------
    def td_target(self, batch: AENReplayBufferSamples, noise: th.Tensor | None = None) -> th.Tensor:
        """y = r + gamma (1 - done) min_j Q'_j(x', clip(pi'(s'^i) + eps~, -1, 1), clip(e'(s'^{-i}), -1, 1)).

        eps~ = clip(noise, -target_noise_clip, target_noise_clip), ``noise`` ~ N(0, target_policy_noise) of the
        actions' shape; ``None`` draws it here from torch's RNG.
        """
        with th.no_grad():
            if noise is None:
                noise = batch.actions.clone().normal_(0, self.target_policy_noise)
            noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
            next_actions = (self.actor_target(batch.next_observations) + noise).clamp(-1, 1)
            next_partner = None if self.aen_target is None else self.aen_target(batch.next_observations).clamp(-1, 1)
            next_q = th.cat(
                self.critic_target(batch.next_observations, self.policy.critic_input(next_actions, next_partner)),
                dim=1,
            )
            next_q, _ = th.min(next_q, dim=1, keepdim=True)
            return batch.rewards + (1 - batch.dones) * self._discounts(batch) * next_q

    def critic_loss(self, batch: AENReplayBufferSamples, critic_partner: th.Tensor | None, target_q: th.Tensor) -> th.Tensor:
        """sum_j MSE(Q_j(x, a^i, a^o_stored), y)."""
        current_q = self.critic(batch.observations, self.policy.critic_input(batch.actions, critic_partner))
        loss = sum(F.mse_loss(q, target_q) for q in current_q)
        assert isinstance(loss, th.Tensor)
        return loss

    def _actor_and_aen_losses(
        self, batch: AENReplayBufferSamples, partner_actions: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """Actor: maximise Q_1(x, pi(s^i), a^o_stored). AEN: maximise Q_1(x, a^i, e(s^{-i})) (the paper's
        objective) and/or match the partners' observed action.

        Both Q_1 terms go through one critic call on the stacked batch [x; x] (same numbers as two calls,
        less overhead), with the critic's weights frozen: these losses must not train it (the compiled step
        calls the same terms with the critic's weights as constants).
        """
        with frozen(self.critic):
            return self._actor_and_aen_loss_terms(batch, partner_actions)

    def _actor_and_aen_loss_terms(
        self, batch: AENReplayBufferSamples, partner_actions: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor | None]:
        x = batch.observations
        own = self.actor(x)
        if self.aen is None:
            q1 = self.critic.q1_forward(x, self.policy.critic_input(own, None))
            return self._actor_objective(q1, own, batch.actions), None
        estimate = self.aen(x)
        n = x.shape[0]
        if self._aen_uses_q:
            q1 = self.critic.q1_forward(
                th.cat([x, x]),
                th.cat([self.policy.critic_input(own, partner_actions), self.policy.critic_input(batch.actions, estimate)]),
            )
            actor_loss, aen_loss = self._actor_objective(q1[:n], own, batch.actions), -q1[n:].mean()
        else:
            q1 = self.critic.q1_forward(x, self.policy.critic_input(own, partner_actions))
            actor_loss = self._actor_objective(q1, own, batch.actions)
            aen_loss = th.zeros((), device=x.device)
        # Beyond the paper: regress on the partners' action read from their state change.
        return actor_loss, self._add_observed_aen_loss(aen_loss, estimate, batch)

    def _target_networks(self) -> SoftUpdate:
        aen_params, aen_stats = self._aen_target_pairs()
        return SoftUpdate(
            [(self.critic.parameters(), self.critic_target.parameters()),
             (self.actor.parameters(), self.actor_target.parameters()), *aen_params],
            [(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target),
             (self.actor_batch_norm_stats, self.actor_batch_norm_stats_target), *aen_stats],
        )

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        optimizers = [self.actor.optimizer, self.critic.optimizer, *self._aen_optimizers()]
        if self.compile_update:
            self._compiled_train(gradient_steps, batch_size, optimizers)
            self._update_actor_average(gradient_steps)
            return
        self.policy.set_training_mode(True)
        self._update_learning_rate(optimizers)

        critic_losses: list[float] = []
        actor_losses: list[float] = []
        aen_losses: list[float] = []
        ops = EagerOps(self)
        for _ in range(gradient_steps):
            self._n_updates += 1
            # Sample a minibatch (x, a^i, a^o, r, x', done) from B, then Algorithm 1's step (gradient_step.td3_step:
            # critics on y; every d-th step the actor and the AEN ascend Q_1 and all targets move by tau)
            batch = cast(AENReplayBufferSamples, self.replay_buffer.sample(batch_size, env=self._vec_normalize_env))
            critic_loss, actor_loss, aen_loss = td3_step(self, ops, batch, None, self._n_updates % self.policy_delay == 0)
            for losses, loss in ((critic_losses, critic_loss), (actor_losses, actor_loss), (aen_losses, aen_loss)):
                if loss is not None:
                    losses.append(loss.item())

        self._record_train_losses(critic_loss=critic_losses, actor_loss=actor_losses, aen_loss=aen_losses)
        self._update_actor_average(gradient_steps)

    def learn(
        self: SelfAENTD3,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "AENTD3",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfAENTD3:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
