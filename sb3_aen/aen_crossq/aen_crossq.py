"""AEN-CrossQ: CrossQ whose critics value (x, a^i, a^o), with a^o the Action Estimation Network's guess of a^{-i}.

CrossQ (Bhatt et al., 2024; sb3-contrib) drops target networks: the critics see the current and the next
transition in one batch-renormalised forward, so both halves are normalised with the same statistics. The AEN
enters that forward twice, as AEN-SAC's enters its critic and its target: the current half is (x, a^i,
a^o_stored), the estimate stored at collection, the next half (x', a', clip(e(s'^{-i}), -1, 1)) with the *online*
AEN (CrossQ's target reads the online actor; there is no target AEN to read). Batch Renorm modes follow CrossQ:
actor and AEN evaluate x' in eval mode, the critics run the joint forward in train mode and are in eval mode
when actor and AEN ascend them; actor and AEN are in train mode for their own update's forward.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar, cast

import torch as th
from gymnasium import spaces
from sb3_contrib.crossq.crossq import CrossQ
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from torch.nn import functional as F

from sb3_aen.aen_crossq.policies import AENCrossQPolicy, BatchRenormActionEstimator, MlpPolicy
from sb3_aen.common.aen_mixin import AENMixin
from sb3_aen.common.buffers import AENReplayBufferSamples
from sb3_aen.common.compiled_update import CompiledUpdateMixin
from sb3_aen.common.entropy import EntropyCoefficientMixin
from sb3_aen.common.exploration import ExplorationOptionsMixin
from sb3_aen.common.layout import ObservationLayout

SelfAENCrossQ = TypeVar("SelfAENCrossQ", bound="AENCrossQ")


# ignore[misc] below: AENMixin declares replay_buffer as the AENReplayBuffer it builds (SB3: ReplayBuffer | None)
class AENCrossQ(AENMixin, CompiledUpdateMixin, EntropyCoefficientMixin, ExplorationOptionsMixin, CrossQ):  # type: ignore[misc]
    """AEN-CrossQ for one agent of a cooperative team, as an ordinary SB3 off-policy algorithm.

    Per gradient step, with alpha the entropy coefficient and a^o the stored estimate:

    - critics, one forward in train mode on the stacked batch [(x, a^i, a^o); (x', a', clip(e(s'^{-i}), -1, 1))],
      ``a' ~ pi(.|s'^i)``: ``0.5 sum_j MSE(Q_j(x, a^i, a^o), y)``, ``y = r + gamma (1 - done) (min_j Q_j(x', a',
      e(s'^{-i})) - alpha log pi(a'|s'^i))`` with no gradient through y (:meth:`critic_forward`);
    - every ``policy_delay`` steps, critics in eval mode: actor ``mean(alpha log pi(a|s^i) - min_j Q_j(x, a,
      a^o))`` (CrossQ's), AEN ``-mean(min_j Q_j(x, a^i, e(s^{-i})))`` (deterministic: no entropy term), alpha
      SAC's temperature loss when ``ent_coef="auto"``. The observed objectives (``aen_objective``) work as in
      AEN-TD3.

    No target networks, hence no ``tau`` and no ``target_update_interval``.

    :param policy: ``"MlpPolicy"`` or an :class:`AENCrossQPolicy` subclass.
    :param env: the agent's view (a gymnasium env or VecEnv whose observation is x and action is a^i).
    :param observation_layout: :class:`ObservationLayout` or its dict form (which entries of x are s^i, s^{-i}
        and shared features). Saved in the zip.
    :param partner_action_space: gymnasium Box of the partners' actions (concatenated in partner order).
    :param independent: ``True``: no AEN, critics on (x, a^i) only (independent CrossQ, the ablation).
    :param aen_objective: ``"q"`` (default), ``"observed"`` or ``"q+observed"``, as in :class:`~sb3_aen.AENTD3`.
    :param partner_action_observation: for the observed objectives, ``dict(indices=[...], dt=...)``.
    :param actor_view: ``"own"`` (s^i, default) or ``"local"`` (all of x), as in :class:`~sb3_aen.AENTD3`.
    :param critic_partner_action: ``"estimate"`` (default) or ``"observed"``, as in :class:`~sb3_aen.AENTD3`.
    :param warmup_action_std: Gaussian warm-up actions (see :mod:`sb3_aen.common.exploration`).
    :param actor_init_scale: scale of the actor's mean layer at construction (None: PyTorch's default).
    :param actor_bc_weight: weight of a behaviour-cloning term on the sampled action; the soft value
        ``min_j Q_j - alpha log pi`` is then divided by its batch mean magnitude, as TD3+BC does with Q_1.
    :param compile_update: refused (``True`` raises a ValueError naming why): AEN-CrossQ has no compiled step, its
        Batch Renorm layers update their running statistics inside the critics' forward, which a
        ``torch.func.grad`` transform may not mutate. The parameter exists so that ``--set compile_update=true``
        says so in one line.
    :param learning_rate: Adam learning rate for actor, AEN, critics and entropy coefficient (CrossQ's 1e-3).
    :param buffer_size: replay buffer size.
    :param learning_starts: steps of warm-up actions before learning starts.
    :param batch_size: minibatch size.
    :param gamma: discount factor.
    :param n_steps: n-step returns for the critics' targets (SB3's ``n_steps``: the discounted sum of up to n
        rewards, bootstrapped from x_{t+n} with gamma^k); a^o and the observed partner action stay one-step.
    :param train_freq: update the model every ``train_freq`` steps (or ``(n, "episode")``).
    :param gradient_steps: gradient steps per rollout (-1: as many as env steps collected).
    :param action_noise: extra exploration noise (CrossQ usually needs none).
    :param replay_buffer_class: must be :class:`~sb3_aen.common.buffers.AENReplayBuffer` or a subclass (default).
    :param replay_buffer_kwargs: extra arguments for the replay buffer.
    :param optimize_memory_usage: SB3's memory-efficient buffer variant.
    :param ent_coef: entropy coefficient alpha, ``"auto"`` / ``"auto_<init>"`` to learn it, or a float.
    :param target_entropy: target entropy when learning alpha (``"auto"``: -dim(a^i)).
    :param policy_delay: update actor, AEN and alpha once every this many critic updates (CrossQ's 3).
    :param use_sde: generalized State Dependent Exploration instead of action noise.
    :param sde_sample_freq: resample the gSDE noise every n steps (-1: only at rollout start).
    :param use_sde_at_warmup: use gSDE instead of the warm-up actions before learning starts.
    :param stats_window_size: episodes averaged in the rollout logs.
    :param tensorboard_log: TensorBoard log folder (None: none).
    :param policy_kwargs: extra policy arguments (``net_arch``, ``aen_net_arch``, ``batch_norm``...).
    :param verbose: 0 none, 1 info, 2 debug.
    :param seed: random seed.
    :param device: torch device.
    :param _init_setup_model: build the networks now (``load`` passes False).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    INDEPENDENT_LABEL = "independent CrossQ"
    policy: AENCrossQPolicy

    def __init__(
        self,
        policy: str | type[AENCrossQPolicy],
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
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        gamma: float = 0.99,
        n_steps: int = 1,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        ent_coef: str | float = "auto",
        target_entropy: str | float = "auto",
        policy_delay: int = 3,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        use_sde_at_warmup: bool = False,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            gamma=gamma,
            n_steps=n_steps,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=self._aen_replay_buffer_class(replay_buffer_class),
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            ent_coef=ent_coef,
            target_entropy=target_entropy,
            policy_delay=policy_delay,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            use_sde_at_warmup=use_sde_at_warmup,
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
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        if self.policy_delay < 1:
            raise ValueError(f"policy_delay must be >= 1, got {self.policy_delay}")
        super()._setup_model()  # AENMixin -> CrossQ (buffer, policy, entropy coefficient); no target AEN
        self._apply_actor_init_scale()
        self._setup_compiled_update_check()  # refuses compile_update=True by name: see its docstring

    def _set_aen_bn_mode(self, mode: bool) -> None:
        if self.aen is not None:
            cast(BatchRenormActionEstimator, self.aen).set_bn_training_mode(mode)  # AENCrossQPolicy.make_aen builds it

    # -- training -------------------------------------------------------------------------------------
    def critic_forward(
        self, batch: AENReplayBufferSamples, ent_coef: th.Tensor, partner_actions: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor]:
        """CrossQ's joint forward: ``(Q_j(x, a^i, a^o) for each j, stacked (n_critics, batch, 1), the target y)``.

        One critic call in train mode on [(x, a^i, a^o); (x', a', clip(e(s'^{-i}), -1, 1))]; a' ~ pi(.|s'^i) and
        e(s'^{-i}) are computed in eval mode without gradient, a' drawn from torch's RNG. y carries no gradient.
        """
        x, x_next = batch.observations, batch.next_observations
        with th.no_grad():
            self.actor.set_bn_training_mode(False)
            self._set_aen_bn_mode(False)
            next_actions, next_log_prob = self.actor.action_log_prob(x_next)
            next_partner = None if self.aen is None else self.aen(x_next).clamp(-1, 1)
        all_actions = th.cat(
            [self.policy.critic_input(batch.actions, partner_actions), self.policy.critic_input(next_actions, next_partner)]
        )
        self.critic.set_bn_training_mode(True)
        all_q = th.cat(self.critic(th.cat([x, x_next]), all_actions), dim=1)
        self.critic.set_bn_training_mode(False)
        current_q, next_q = th.split(all_q, x.shape[0], dim=0)
        with th.no_grad():
            next_v = th.min(next_q, dim=1, keepdim=True)[0] - ent_coef * next_log_prob.reshape(-1, 1)
            target_q = batch.rewards + (1 - batch.dones) * self._discounts(batch) * next_v
        return current_q.T[..., None], target_q

    def _actor_and_aen_losses(
        self,
        batch: AENReplayBufferSamples,
        partner_actions: th.Tensor | None,
        actions_pi: th.Tensor,
        log_prob: th.Tensor,
        ent_coef: th.Tensor,
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """Actor: CrossQ's loss with a^o_stored in the critics. AEN: ascend min_j Q_j(x, a^i, e(s^{-i})).

        The critics are in eval mode (their running statistics), so the one call on the stacked batch [x; x] is
        the two calls on x; their weights are frozen. The AEN's forward is in train mode, as the actor's.
        """
        x = batch.observations
        n = x.shape[0]
        self.critic.set_bn_training_mode(False)
        self.critic.requires_grad_(False)
        try:
            if self.aen is None:
                q = th.cat(self.critic(x, self.policy.critic_input(actions_pi, None)), dim=1)
                soft_q = th.min(q, dim=1, keepdim=True)[0] - ent_coef * log_prob
                return self._actor_objective(soft_q, actions_pi, batch.actions), None
            self._set_aen_bn_mode(True)
            estimate = self.aen(x)
            self._set_aen_bn_mode(False)
            if self._aen_uses_q:
                q = th.cat(
                    self.critic(
                        th.cat([x, x]),
                        th.cat(
                            [
                                self.policy.critic_input(actions_pi, partner_actions),
                                self.policy.critic_input(batch.actions, estimate),
                            ]
                        ),
                    ),
                    dim=1,
                )
                min_q = th.min(q, dim=1, keepdim=True)[0]
                aen_loss = -min_q[n:].mean()
                min_q_pi = min_q[:n]
            else:
                q = th.cat(self.critic(x, self.policy.critic_input(actions_pi, partner_actions)), dim=1)
                min_q_pi = th.min(q, dim=1, keepdim=True)[0]
                aen_loss = th.zeros((), device=x.device)
        finally:
            self.critic.requires_grad_(True)
        actor_loss = self._actor_objective(min_q_pi - ent_coef * log_prob, actions_pi, batch.actions)
        return actor_loss, self._add_observed_aen_loss(aen_loss, estimate, batch)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        # Batch Renorm layers run in train mode only for the forwards that should update their statistics
        self.actor.set_bn_training_mode(False)
        self._set_aen_bn_mode(False)
        self.critic.set_bn_training_mode(False)
        optimizers = [self.actor.optimizer, self.critic.optimizer, *self._aen_optimizers()]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)

        ent_coef_losses: list[float] = []
        ent_coefs: list[float] = []
        critic_losses: list[float] = []
        actor_losses: list[float] = []
        aen_losses: list[float] = []
        for _ in range(gradient_steps):
            self._n_updates += 1
            batch = cast(AENReplayBufferSamples, self.replay_buffer.sample(batch_size, env=self._vec_normalize_env))
            critic_partner, partner_actions = self._update_partner_actions(batch)
            if self.use_sde:
                self.actor.reset_noise()
            ent_coef = self._current_ent_coef()  # before the critic: CrossQ's joint forward needs it for y
            ent_coefs.append(ent_coef.item())

            current_q, target_q = self.critic_forward(batch, ent_coef, critic_partner)
            critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q)
            assert isinstance(critic_loss, th.Tensor)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            if self._n_updates % self.policy_delay != 0:
                continue
            self.actor.set_bn_training_mode(True)
            actions_pi, log_prob = self.actor.action_log_prob(batch.observations)
            self.actor.set_bn_training_mode(False)
            log_prob = log_prob.reshape(-1, 1)
            ent_coef_loss = self._step_ent_coef(log_prob)  # on the actor's steps only, as CrossQ does
            if ent_coef_loss is not None:
                ent_coef_losses.append(ent_coef_loss.item())

            actor_loss, aen_loss = self._actor_and_aen_losses(batch, partner_actions, actions_pi, log_prob, ent_coef)
            self._step_actor_and_aen(actor_loss, aen_loss, actor_losses, aen_losses)

        self._record_train_losses(ent_coef=ent_coefs, critic_loss=critic_losses, actor_loss=actor_losses,
                                  ent_coef_loss=ent_coef_losses, aen_loss=aen_losses)

    def learn(
        self: SelfAENCrossQ,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "AENCrossQ",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfAENCrossQ:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
