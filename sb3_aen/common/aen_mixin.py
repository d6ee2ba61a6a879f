"""The algorithm side of an AEN algorithm: what turns an SB3 off-policy algorithm into its AEN variant.

:class:`AENMixin` goes in front of the SB3 algorithm (``class AENTD3(AENMixin, ..., TD3)``) and owns what
does not depend on how the algorithm trains its actor and critics:

- the settings (``observation_layout``, ``partner_action_space``, ``independent``, ``aen_objective``,
  ``partner_action_observation``, ``actor_view``, ``critic_partner_action``), validated in ``_setup_model``
  and saved in the zip;
- the aliases ``aen`` / ``aen_target`` of the policy's networks and their batch-norm statistics;
- the rollout: a^o = e(s^{-i}) is computed on the observation the action was chosen on and staged in the
  :class:`~sb3_aen.common.buffers.AENReplayBuffer` with every transition;
- the diagnostics hooks the :class:`~sb3_aen.multiagent.Coordinator` reads (``has_aen``,
  ``estimate_partner_actions``);
- the pieces of the AEN's update every algorithm shares (the observed-action loss, the soft update of the
  target AEN) and the persistence of the AEN's optimizer.

The algorithm itself writes ``train`` (its TD target, its actor loss, and where the AEN's loss enters) and
uses ``self.policy.critic_input(a^i, a^o)`` for every critic call.
"""

from __future__ import annotations

import warnings

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.utils import get_parameters_by_name
from torch.nn import functional as F

from sb3_aen.common.aen_policy import ActionEstimator, check_actor_view, require_layout, require_partner_space
from sb3_aen.common.buffers import AENReplayBuffer, AENReplayBufferSamples
from sb3_aen.common.fast_update import FastUpdateMixin, TensorPair
from sb3_aen.common.layout import ObservationLayout


class AENMixin(FastUpdateMixin):
    """Adds the Action Estimation Network to an SB3 off-policy algorithm (see the module docstring).

    The subclass's ``__init__`` calls :meth:`_aen_replay_buffer_class` on its ``replay_buffer_class`` before
    the SB3 constructor (with ``_init_setup_model=False``), then :meth:`_init_aen`, then ``_setup_model``.
    """

    AEN_OBJECTIVES = ("q", "observed", "q+observed")
    #: how errors and tables name this algorithm's ``independent=True`` ablation (each algorithm sets its own)
    INDEPENDENT_LABEL = "independent"
    CRITIC_PARTNER_ACTIONS = ("estimate", "observed")

    aen: ActionEstimator | None
    aen_target: ActionEstimator | None
    replay_buffer: AENReplayBuffer
    observation_layout: dict[str, Any] | None
    partner_action_space: spaces.Box | None
    independent: bool
    aen_objective: str
    partner_action_observation: dict[str, Any] | None
    # "own" for zips saved before the option existed: SB3's load keeps __init__'s default when the zip lacks it.
    actor_view: str = "own"
    critic_partner_action: str = "estimate"

    @classmethod
    def _aen_replay_buffer_class(cls, replay_buffer_class: type[ReplayBuffer] | None) -> type[AENReplayBuffer]:
        if replay_buffer_class is None:
            return AENReplayBuffer
        if not (isinstance(replay_buffer_class, type) and issubclass(replay_buffer_class, AENReplayBuffer)):
            raise ValueError(
                f"{cls.__name__} stores a^o with every transition: replay_buffer_class must subclass "
                f"AENReplayBuffer, got {replay_buffer_class}"
            )
        return replay_buffer_class

    def _init_aen(
        self,
        observation_layout: ObservationLayout | dict[str, Any] | None,
        partner_action_space: spaces.Box | None,
        independent: bool,
        aen_objective: str,
        partner_action_observation: dict[str, Any] | None,
        actor_view: str = "own",
        critic_partner_action: str = "estimate",
    ) -> None:
        # Stored as plain data so the zip's JSON part shows the layout to anyone who opens it.
        self.observation_layout = (
            ObservationLayout.coerce(observation_layout).to_dict() if observation_layout is not None else None
        )
        self.partner_action_space = partner_action_space
        self.independent = bool(independent)
        self.aen_objective = aen_objective
        self.partner_action_observation = partner_action_observation
        self.actor_view = actor_view
        self.critic_partner_action = critic_partner_action

    # -- setup ----------------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        name = type(self).__name__
        layout = require_layout(self.observation_layout, name)
        layout.validate(self.observation_space)  # type: ignore[attr-defined]
        self.partner_action_space = require_partner_space(self.partner_action_space, name)
        self._check_aen_objective()
        self.actor_view = check_actor_view(self.actor_view, name)
        given = self.policy_kwargs.get("actor_view", self.actor_view)  # type: ignore[has-type]
        if given != self.actor_view:
            raise ValueError(
                f"{name}: policy_kwargs actor_view={given!r} contradicts actor_view={self.actor_view!r}; "
                "set it once, as the algorithm's actor_view"
            )
        self.policy_kwargs = {  # type: ignore[has-type]
            **self.policy_kwargs,  # type: ignore[has-type]
            "observation_layout": layout.to_dict(),
            "partner_action_space": self.partner_action_space,
            "independent": self.independent,
            "actor_view": self.actor_view,
        }
        self.replay_buffer_kwargs = {  # type: ignore[has-type]
            **self.replay_buffer_kwargs,  # type: ignore[has-type]
            "partner_action_dim": int(np.prod(self.partner_action_space.shape)),
        }
        n_steps = int(getattr(self, "n_steps", 1))
        if n_steps < 1:
            raise ValueError(f"{name}: n_steps must be >= 1, got {n_steps}")
        if n_steps > 1:
            # SB3 sets n-step returns up only for its own buffer class; ours takes them as buffer arguments
            if self.optimize_memory_usage:  # type: ignore[attr-defined]
                raise ValueError(f"{name}: n_steps > 1 needs optimize_memory_usage=False (as SB3's NStepReplayBuffer)")
            self.replay_buffer_kwargs.update(n_steps=n_steps, gamma=self.gamma)  # type: ignore[attr-defined]
        # The SB3 algorithm's _setup_model -> OffPolicyAlgorithm._setup_model builds buffer and policy, then aliases.
        with warnings.catch_warnings():
            # SB3 warns that n_steps is ignored with a custom buffer class: not so here, see above
            warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because a custom")
            super()._setup_model()  # type: ignore[misc]
        self._tell_buffer_what_to_observe()
        self.aen_batch_norm_stats = get_parameters_by_name(self.aen, ["running_"]) if self.aen is not None else []
        self.aen_batch_norm_stats_target = (
            get_parameters_by_name(self.aen_target, ["running_"]) if self.aen_target is not None else []
        )

    @property
    def _observes_partner_actions(self) -> bool:
        """Whether anything reads the partners' action from their state change (an AEN objective or the critics)."""
        return self.aen_objective != "q" or self.critic_partner_action == "observed"

    def _check_aen_objective(self) -> None:
        if self.aen_objective not in self.AEN_OBJECTIVES:
            raise ValueError(f"aen_objective must be one of {self.AEN_OBJECTIVES}, got {self.aen_objective!r}")
        if self.critic_partner_action not in self.CRITIC_PARTNER_ACTIONS:
            raise ValueError(
                f"critic_partner_action must be one of {self.CRITIC_PARTNER_ACTIONS} ('estimate': the AEN's estimate "
                "stored at collection, the paper; 'observed': the partners' action read from their state change), "
                f"got {self.critic_partner_action!r}"
            )
        if self.critic_partner_action == "observed" and self.independent:
            raise ValueError(
                "critic_partner_action='observed' needs critics on (x, a^i, a^o); the independent ablation "
                "(independent=True) has none"
            )
        if not self._observes_partner_actions:
            return
        spec = self.partner_action_observation
        if not isinstance(spec, dict) or "indices" not in spec or "dt" not in spec:
            what = (
                f"aen_objective={self.aen_objective!r}" if self.aen_objective != "q"
                else "critic_partner_action='observed'"
            )
            raise ValueError(f"{what} needs partner_action_observation=dict(indices=[...], dt=...)")
        indices = [int(i) for i in spec["indices"]]
        dim = int(np.prod(self.partner_action_space.shape))  # type: ignore[union-attr]
        n = int(np.prod(self.observation_space.shape))  # type: ignore[attr-defined]
        if len(indices) != dim:
            raise ValueError(
                f"partner_action_observation.indices has {len(indices)} entries, the partners' action has {dim}"
            )
        if any(i < 0 or i >= n for i in indices):
            raise ValueError(f"partner_action_observation.indices {indices} out of range for an observation of size {n}")
        if not float(spec["dt"]) > 0:
            raise ValueError(f"partner_action_observation.dt must be > 0, got {spec['dt']}")
        self.partner_action_observation = {"indices": indices, "dt": float(spec["dt"])}

    def _create_aliases(self) -> None:
        super()._create_aliases()  # type: ignore[misc]
        self.aen = self.policy.aen  # type: ignore[attr-defined]
        self.aen_target = self.policy.aen_target  # type: ignore[attr-defined]

    @property
    def layout(self) -> ObservationLayout:
        """The observation layout as an :class:`ObservationLayout`."""
        return ObservationLayout.coerce(self.observation_layout)  # type: ignore[arg-type]

    @property
    def has_aen(self) -> bool:
        """False for the independent ablation (``independent=True``)."""
        return self.aen is not None

    # -- rollout and diagnostics: a^o = e(s^{-i}) is computed and stored with every transition ----------
    def _estimate_scaled(self, obs: np.ndarray) -> np.ndarray:
        """AEN output in the partners' rescaled [-1, 1] units, for a batch of (preprocessed) observations."""
        assert self.aen is not None
        obs_tensor, _ = self.policy.obs_to_tensor(obs)  # type: ignore[attr-defined]
        with th.no_grad():
            return self.aen(obs_tensor).cpu().numpy()

    def estimate_partner_actions(self, observation: np.ndarray) -> np.ndarray:
        """The AEN's estimate a^o of the partners' actions, in the partners' action units.

        :param observation: one observation of this agent's view, or a batch of them.
        :return: the estimate, shaped like the partners' action space (with a batch dimension if given one).
        """
        if self.aen is None:
            raise RuntimeError(
                f"This {type(self).__name__} model is the independent ablation ({self.INDEPENDENT_LABEL}, "
                "independent=True): it has no AEN"
            )
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        scaled = self._estimate_scaled(obs.reshape(1, -1) if single else obs)
        unscaled = self.policy.unscale_partner_action(scaled)  # type: ignore[attr-defined]
        return unscaled[0] if single else unscaled

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        # self._last_obs is the observation the action was chosen on (normalized if VecNormalize is used,
        # which is also what the networks see at training time).
        if isinstance(replay_buffer, AENReplayBuffer):
            if self.aen is not None:
                replay_buffer.stage_partner_actions(self._estimate_scaled(self._last_obs))  # type: ignore[attr-defined]
            else:
                replay_buffer.stage_partner_actions(np.zeros((self.n_envs, replay_buffer.partner_action_dim)))  # type: ignore[attr-defined]
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)  # type: ignore[misc]

    def _discounts(self, batch: AENReplayBufferSamples) -> th.Tensor | float:
        """The target's bootstrap factor: gamma, or with n-step returns gamma^k per row (k <= n: the steps summed)."""
        return batch.discounts if batch.discounts is not None else self.gamma  # type: ignore[attr-defined]

    # -- pieces of the AEN's update ---------------------------------------------------------------------
    def _tell_buffer_what_to_observe(self) -> None:
        """Let the buffer return the raw state change of the partners' actuated joints with every sample."""
        if isinstance(self.replay_buffer, AENReplayBuffer):
            spec = self.partner_action_observation if self._observes_partner_actions else None
            self.replay_buffer.observed_state_indices = None if spec is None else np.asarray(spec["indices"])

    def load_replay_buffer(self, *args: Any, **kwargs: Any) -> None:
        super().load_replay_buffer(*args, **kwargs)  # type: ignore[misc]
        self._tell_buffer_what_to_observe()  # a buffer pickled by an older version lacks the setting

    def observed_partner_actions(self, batch: AENReplayBufferSamples) -> th.Tensor:
        """The partners' action as seen in their state change, in the partners' rescaled [-1, 1] units.

        Read from the raw observations the buffer stored (``batch.partner_state_change``), so that
        ``VecNormalize(norm_obs=True)`` does not rescale it; from the sampled observations otherwise.
        """
        spec = self.partner_action_observation
        assert spec is not None
        change = batch.partner_state_change
        if change is None:
            idx = th.as_tensor(spec["indices"], device=batch.observations.device)
            change = batch.next_observations.index_select(1, idx) - batch.observations.index_select(1, idx)
        rate = change / spec["dt"]
        low = th.as_tensor(self.partner_action_space.low, device=rate.device)  # type: ignore[union-attr]
        high = th.as_tensor(self.partner_action_space.high, device=rate.device)  # type: ignore[union-attr]
        return (2.0 * (rate - low) / (high - low) - 1.0).clamp(-1.0, 1.0)

    @property
    def _aen_uses_q(self) -> bool:
        return self.aen_objective in ("q", "q+observed")

    def _add_observed_aen_loss(self, aen_loss: th.Tensor, estimate: th.Tensor, batch: AENReplayBufferSamples) -> th.Tensor:
        """``aen_loss`` plus, for the observed objectives, MSE(e(s^{-i}), the partners' action read from x -> x').

        Beyond the paper. SB3 stores the true terminal observation as x', so every transition is usable.
        """
        if self.aen_objective not in ("observed", "q+observed"):
            return aen_loss
        observed = self.observed_partner_actions(batch)
        return aen_loss + F.mse_loss(estimate, observed)

    def _update_partner_actions(self, batch: AENReplayBufferSamples) -> tuple[th.Tensor | None, th.Tensor | None]:
        """a^o for this update's critic loss and for its actor loss.

        ``critic_partner_action="estimate"`` (the paper): both are a^o_stored, the AEN's estimate at collection.
        ``"observed"`` (beyond the paper; MADDPG's critics on the others' actual actions, here as each agent
        sees them): the critics learn on the partners' action read from their state change, and the AEN's
        estimate enters only the TD target (the target AEN) and the actor's update (the AEN now, no gradient).
        """
        if self.aen is None:
            return None, None
        if self.critic_partner_action != "observed":
            return batch.partner_actions, batch.partner_actions
        with th.no_grad():
            estimate = self.aen(batch.observations)
        return self.observed_partner_actions(batch), estimate

    def _step_actor_and_aen(
        self, actor_loss: th.Tensor, aen_loss: th.Tensor | None, actor_losses: list[float], aen_losses: list[float]
    ) -> None:
        """One optimizer step of the actor and (if there is one) the AEN, their losses logged in the lists.

        One backward for both: the actor's loss does not depend on the AEN nor the AEN's on the actor (each is
        computed with the other's output as a constant and the critics frozen), so the sum's gradients are each
        loss's own.
        """
        actor_losses.append(actor_loss.item())
        self.actor.optimizer.zero_grad()  # type: ignore[attr-defined]
        if aen_loss is not None:
            aen_losses.append(aen_loss.item())
            self.aen.optimizer.zero_grad()  # type: ignore[union-attr]
            (actor_loss + aen_loss).backward()
            self.aen.optimizer.step()  # type: ignore[union-attr]
        else:
            actor_loss.backward()
        self.actor.optimizer.step()  # type: ignore[attr-defined]

    def _record_train_losses(self, **losses: list[float]) -> None:
        """``train/n_updates`` and the mean of each non-empty list as ``train/<name>`` (SB3's train log keys)."""
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")  # type: ignore[attr-defined]
        for name, values in losses.items():
            if values:
                self.logger.record(f"train/{name}", np.mean(values))  # type: ignore[attr-defined]

    def _aen_optimizers(self) -> list[th.optim.Optimizer]:
        return [self.aen.optimizer] if self.aen is not None else []  # type: ignore[list-item]

    def _aen_target_pairs(self) -> tuple[list[TensorPair], list[TensorPair]]:
        """e' <- tau e + (1 - tau) e' (batch-norm statistics copied): the pairs for the learner's SoftUpdate."""
        if self.aen is None or self.aen_target is None:
            return [], []
        return [(self.aen.parameters(), self.aen_target.parameters())], [
            (self.aen_batch_norm_stats, self.aen_batch_norm_stats_target)
        ]

    # -- persistence: the AEN, its target (inside "policy") and its optimizer go into the zip ------------
    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "aen", "aen_target"]  # type: ignore[misc]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()  # type: ignore[misc]
        if self.aen is not None:
            state_dicts = [*state_dicts, "aen.optimizer"]
        return state_dicts, tensors
