"""AEN-SAC: SAC whose critics value (x, a^i, a^o), with a^o the Action Estimation Network's guess of a^{-i}.

The AEN enters exactly as in AEN-TD3 (:mod:`sb3_aen.aen_td3`): the estimate made at collection time is
stored with each transition, the critics are trained on it, the TD target uses the target AEN on x', and the
AEN ascends the critics with the buffer's own action. Everything else is SB3's SAC: the actor is a squashed
Gaussian on s^i, the entropy coefficient is learned (or fixed), the target critics (and the target AEN) move
by ``tau`` every ``target_update_interval`` gradient steps.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar, cast

import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.sac.sac import SAC
from torch.nn import functional as F

from sb3_aen.aen_sac.policies import AENSACPolicy, MlpPolicy
from sb3_aen.common.aen_mixin import AENMixin
from sb3_aen.common.buffers import AENReplayBufferSamples
from sb3_aen.common.compiled_update import CompiledUpdateMixin
from sb3_aen.common.entropy import EntropyCoefficientMixin
from sb3_aen.common.exploration import ExplorationOptionsMixin
from sb3_aen.common.fast_update import SoftUpdate, frozen
from sb3_aen.common.gradient_step import EagerOps, sac_step
from sb3_aen.common.layout import ObservationLayout
from sb3_aen.common.squashed_gaussian import policy_noise, squashed_sample

SelfAENSAC = TypeVar("SelfAENSAC", bound="AENSAC")


# ignore[misc] below: AENMixin declares replay_buffer as the AENReplayBuffer it builds (SB3: ReplayBuffer | None)
class AENSAC(AENMixin, CompiledUpdateMixin, EntropyCoefficientMixin, ExplorationOptionsMixin, SAC):  # type: ignore[misc]
    """AEN-SAC for one agent of a cooperative team, as an ordinary SB3 off-policy algorithm.

    Per gradient step, with alpha the entropy coefficient and a^o the stored estimate:

    - critics: ``0.5 sum_j MSE(Q_j(x, a^i, a^o), y)``, ``y = r + gamma (1 - done) (min_j Q'_j(x', a', clip(e'(s'^{-i}),
      -1, 1)) - alpha log pi(a'|s'^i))``, ``a' ~ pi(.|s'^i)`` (:meth:`td_target`);
    - actor: ``mean(alpha log pi(a|s^i) - min_j Q_j(x, a, a^o))``, ``a ~ pi(.|s^i)`` (SAC's);
    - AEN: ``-mean(min_j Q_j(x, a^i, e(s^{-i})))``. AEN-TD3's AEN ascends Q_1 because TD3's actor does; SAC's
      actor ascends the minimum of the twin critics, so AEN-SAC's AEN ascends that minimum too: actor and AEN
      then climb the same, pessimistic, value. The observed objectives (``aen_objective``) work as in AEN-TD3.
    - alpha: SAC's ``-mean(log alpha (log pi + target_entropy))`` when ``ent_coef="auto"``.

    :param policy: ``"MlpPolicy"`` or an :class:`AENSACPolicy` subclass.
    :param env: the agent's view (a gymnasium env or VecEnv whose observation is x and action is a^i).
    :param observation_layout: :class:`ObservationLayout` or its dict form (which entries of x are s^i, s^{-i}
        and shared features). Saved in the zip.
    :param partner_action_space: gymnasium Box of the partners' actions (concatenated in partner order).
    :param independent: ``True``: no AEN, critics on (x, a^i) only (independent SAC, the ablation).
    :param aen_objective: ``"q"`` (default), ``"observed"`` or ``"q+observed"``, as in :class:`~sb3_aen.AENTD3`.
    :param partner_action_observation: for the observed objectives, ``dict(indices=[...], dt=...)``.
    :param actor_view: ``"own"`` (s^i, default) or ``"local"`` (all of x), as in :class:`~sb3_aen.AENTD3`.
    :param critic_partner_action: ``"estimate"`` (default) or ``"observed"``, as in :class:`~sb3_aen.AENTD3`.
    :param warmup_action_std: Gaussian warm-up actions (see :mod:`sb3_aen.common.exploration`).
    :param actor_init_scale: scale of the actor's mean layer at construction (None: PyTorch's default).
    :param actor_bc_weight: weight of a behaviour-cloning term on the sampled action; the soft value
        ``min_j Q_j - alpha log pi`` is then divided by its batch mean magnitude, as TD3+BC does with Q_1.
    :param compile_update: run each gradient step as one ``torch.compile``d program (the same math at float
        tolerance; needs a C++ compiler). Saved in the zip. See :mod:`sb3_aen.common.compiled_sac_update`.
    :param learning_rate: Adam learning rate for actor, AEN, critics and entropy coefficient.
    :param buffer_size: replay buffer size.
    :param learning_starts: steps of warm-up actions before learning starts.
    :param batch_size: minibatch size.
    :param tau: soft update rate of the target critics and the target AEN.
    :param gamma: discount factor.
    :param n_steps: n-step returns for the critics' targets (SB3's ``n_steps``: the discounted sum of up to n
        rewards, bootstrapped from x_{t+n} with gamma^k); a^o and the observed partner action stay one-step.
    :param train_freq: update the model every ``train_freq`` steps (or ``(n, "episode")``).
    :param gradient_steps: gradient steps per rollout (-1: as many as env steps collected).
    :param action_noise: extra exploration noise (SAC usually needs none).
    :param replay_buffer_class: must be :class:`~sb3_aen.common.buffers.AENReplayBuffer` or a subclass (default).
    :param replay_buffer_kwargs: extra arguments for the replay buffer.
    :param optimize_memory_usage: SB3's memory-efficient buffer variant.
    :param ent_coef: entropy coefficient alpha, ``"auto"`` / ``"auto_<init>"`` to learn it, or a float.
    :param target_update_interval: soft-update the targets every this many gradient steps.
    :param target_entropy: target entropy when learning alpha (``"auto"``: -dim(a^i)).
    :param use_sde: generalized State Dependent Exploration instead of action noise.
    :param sde_sample_freq: resample the gSDE noise every n steps (-1: only at rollout start).
    :param use_sde_at_warmup: use gSDE instead of the warm-up actions before learning starts.
    :param stats_window_size: episodes averaged in the rollout logs.
    :param tensorboard_log: TensorBoard log folder (None: none).
    :param policy_kwargs: extra policy arguments (``net_arch``, ``aen_net_arch``, ...).
    :param verbose: 0 none, 1 info, 2 debug.
    :param seed: random seed.
    :param device: torch device.
    :param _init_setup_model: build the networks now (``load`` passes False).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    INDEPENDENT_LABEL = "independent SAC"
    policy: AENSACPolicy

    def __init__(
        self,
        policy: str | type[AENSACPolicy],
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
        learning_rate: float | Schedule = 3e-4,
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
        ent_coef: str | float = "auto",
        target_update_interval: int = 1,
        target_entropy: str | float = "auto",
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
            tau=tau,
            gamma=gamma,
            n_steps=n_steps,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=self._aen_replay_buffer_class(replay_buffer_class),
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            ent_coef=ent_coef,
            target_update_interval=target_update_interval,
            target_entropy=target_entropy,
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
        super()._setup_model()  # AENMixin -> SAC (buffer, policy, entropy coefficient)
        self._apply_actor_init_scale()
        self._setup_compiled_update_check()

    # -- training -------------------------------------------------------------------------------------
    def td_target(self, batch: AENReplayBufferSamples, ent_coef: th.Tensor, noise: th.Tensor | None = None) -> th.Tensor:
        """y = r + gamma (1 - done) (min_j Q'_j(x', a', clip(e'(s'^{-i}), -1, 1)) - alpha log pi(a'|s'^i)).

        a' ~ pi(.|s'^i) (the online actor, as in SAC: there is no target actor) with the reparametrisation noise
        ``noise``; ``None`` draws it from torch's RNG here.
        """
        with th.no_grad():
            x_next = batch.next_observations
            noise = policy_noise(self.use_sde, batch.actions) if noise is None else noise
            next_actions, next_log_prob = squashed_sample(self.actor, x_next, noise)
            next_partner = None if self.aen_target is None else self.aen_target(x_next).clamp(-1, 1)
            next_q = th.cat(self.critic_target(x_next, self.policy.critic_input(next_actions, next_partner)), dim=1)
            next_q, _ = th.min(next_q, dim=1, keepdim=True)
            next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
            return batch.rewards + (1 - batch.dones) * self._discounts(batch) * next_q

    def _actor_and_aen_losses(
        self,
        batch: AENReplayBufferSamples,
        partner_actions: th.Tensor | None,
        actions_pi: th.Tensor,
        log_prob: th.Tensor,
        ent_coef: th.Tensor,
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """Actor: SAC's loss with a^o_stored in the critics. AEN: ascend min_j Q_j(x, a^i, e(s^{-i})).

        Both go through one critic call on the stacked batch [x; x], with the critics' weights frozen (the
        compiled step calls the same terms with the critics' weights as constants).
        """
        with frozen(self.critic):
            return self._actor_and_aen_loss_terms(batch, partner_actions, actions_pi, log_prob, ent_coef)

    def _actor_and_aen_loss_terms(
        self,
        batch: AENReplayBufferSamples,
        partner_actions: th.Tensor | None,
        actions_pi: th.Tensor,
        log_prob: th.Tensor,
        ent_coef: th.Tensor,
    ) -> tuple[th.Tensor, th.Tensor | None]:
        x = batch.observations
        n = x.shape[0]
        if self.aen is None:
            q = th.cat(self.critic(x, self.policy.critic_input(actions_pi, None)), dim=1)
            soft_q = th.min(q, dim=1, keepdim=True)[0] - ent_coef * log_prob
            return self._actor_objective(soft_q, actions_pi, batch.actions), None
        estimate = self.aen(x)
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
        actor_loss = self._actor_objective(min_q_pi - ent_coef * log_prob, actions_pi, batch.actions)
        return actor_loss, self._add_observed_aen_loss(aen_loss, estimate, batch)

    def critic_loss(self, batch: AENReplayBufferSamples, critic_partner: th.Tensor | None, target_q: th.Tensor) -> th.Tensor:
        """0.5 sum_j MSE(Q_j(x, a^i, a^o), y) (SAC's)."""
        current_q = self.critic(batch.observations, self.policy.critic_input(batch.actions, critic_partner))
        loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q)
        assert isinstance(loss, th.Tensor)
        return loss

    def _target_networks(self) -> SoftUpdate:
        aen_params, aen_stats = self._aen_target_pairs()
        return SoftUpdate(
            [(self.critic.parameters(), self.critic_target.parameters()), *aen_params],
            [(self.batch_norm_stats, self.batch_norm_stats_target), *aen_stats],
        )

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        optimizers = [self.actor.optimizer, self.critic.optimizer, *self._aen_optimizers()]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        if self.compile_update:
            self._compiled_train(gradient_steps, batch_size, optimizers)
            return
        self.policy.set_training_mode(True)
        self._update_learning_rate(optimizers)

        ent_coef_losses: list[float] = []
        ent_coefs: list[float] = []
        critic_losses: list[float] = []
        actor_losses: list[float] = []
        aen_losses: list[float] = []
        ops = EagerOps(self)
        for gradient_step in range(gradient_steps):
            batch = cast(AENReplayBufferSamples, self.replay_buffer.sample(batch_size, env=self._vec_normalize_env))
            if self.use_sde:
                self.actor.reset_noise()
            # both reparametrisation noises now, in the order SAC's step draws them (pi(x), then pi(x') in y); then
            # the step (gradient_step.sac_step), the targets moving every target_update_interval-th step
            noise_pi, noise_next = policy_noise(self.use_sde, batch.actions), policy_noise(self.use_sde, batch.actions)
            outputs = sac_step(self, ops, batch, noise_pi, noise_next, gradient_step % self.target_update_interval == 0)
            for losses, value in zip((critic_losses, actor_losses, aen_losses, ent_coefs, ent_coef_losses), outputs,
                                     strict=True):
                if value is not None:
                    losses.append(value.item())

        self._n_updates += gradient_steps
        self._record_train_losses(ent_coef=ent_coefs, actor_loss=actor_losses, critic_loss=critic_losses,
                                  ent_coef_loss=ent_coef_losses, aen_loss=aen_losses)

    def learn(
        self: SelfAENSAC,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "AENSAC",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfAENSAC:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
