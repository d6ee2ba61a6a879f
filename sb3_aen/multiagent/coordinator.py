"""Several SB3 off-policy learners stepping one shared PettingZoo env in lock-step.

SB3's ``OffPolicyAlgorithm.collect_rollouts`` interleaves "pick an action", "step the env", "store the
transition" for one model. A team needs every model to act before the joint env can step, so the
coordinator runs that same loop body itself, calling each model's own hooks in SB3's order
(``_sample_action``, ``num_timesteps``, ``callback.on_step``, ``_update_info_buffer``, ``_store_transition``,
``_update_current_progress_remaining``, ``_on_step``, ``dump_logs``, and ``train`` on the model's own
``train_freq`` / ``gradient_steps`` / ``learning_starts``). Each model therefore keeps its own
``num_timesteps``, replay buffer, logger, callbacks and zip, and an AENTD3 model's ``_store_transition``
stores its a^o exactly as it does under ``model.learn()``.

This module is the loop only. Team checkpoints (the on-disk format) are :mod:`sb3_aen.multiagent.team_checkpoint`;
the AEN's error against the partners' true actions, which only the team can measure, is a per-agent callback
(:mod:`sb3_aen.multiagent.diagnostics`) that the loop adds to every model with an AEN.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.utils import set_random_seed

from sb3_aen import pretrained
from sb3_aen.common.layout import ObservationLayout
from sb3_aen.common.interrupts import StopRequest, TrainingInterrupted, interrupted  # noqa: F401 - TrainingInterrupted: public here too
from sb3_aen.multiagent import sb3_rollout, team_checkpoint
from sb3_aen.multiagent.team_callbacks import TeamProgressBarCallback
from sb3_aen.multiagent.diagnostics import AENErrorCallback, has_aen
from sb3_aen.multiagent.views import AgentVecEnv, AgentViewSpec, make_view_specs


class _TeamLogger(Logger):
    """The logger team-level callbacks see: every record goes to every agent's own logger.

    A team metric (e.g. ``eval/mean_reward``) thus lands in each agent's TensorBoard run, next to that
    agent's training curves; ``dump`` writes each agent's logger at the agent's own ``num_timesteps``.
    """

    def __init__(self, coordinator: Coordinator) -> None:
        super().__init__(folder=None, output_formats=[])
        self._coordinator = coordinator

    def record(self, key: str, value: Any, exclude: str | tuple[str, ...] | None = None) -> None:
        for model in self._coordinator.models.values():
            model.logger.record(key, value, exclude)

    def record_mean(self, key: str, value: Any, exclude: str | tuple[str, ...] | None = None) -> None:
        for model in self._coordinator.models.values():
            model.logger.record_mean(key, value, exclude)

    def dump(self, step: int = 0) -> None:
        for model in self._coordinator.models.values():
            model.logger.dump(step=model.num_timesteps)


class _JointStep(NamedTuple):
    """What one ``env.step`` returned, plus the observation the next step starts from (a reset's, at an end)."""

    obs: dict[str, np.ndarray]
    shared: np.ndarray | None
    rewards: dict[str, float]
    terminations: dict[str, bool]
    truncations: dict[str, bool]
    infos: dict[str, dict]
    done: bool
    next_obs: dict[str, np.ndarray]
    next_shared: np.ndarray | None

    def locals(self) -> dict[str, Any]:
        return {
            "new_joint_obs": self.obs,
            "new_shared": self.shared,
            "rewards": self.rewards,
            "terminations": self.terminations,
            "truncations": self.truncations,
            "infos": self.infos,
            "done": self.done,
        }


class _AgentState:
    """Per-agent bookkeeping of one ``learn`` call: what SB3 keeps in ``collect_rollouts``' local variables."""

    __slots__ = ("callback", "ep_len", "ep_return", "episodes", "rollout_open", "steps")

    def __init__(self, callback: BaseCallback) -> None:
        self.callback = callback
        self.rollout_open = False
        self.steps = 0
        self.episodes = 0
        self.ep_return = 0.0
        self.ep_len = 0


def _note(exc: BaseException, text: str) -> None:
    # Keep the original exception (type, message, traceback) and only add where it happened.
    if hasattr(exc, "add_note"):
        exc.add_note(text)


class Coordinator:
    """Train, save and run a team of SB3 off-policy learners on one PettingZoo ``ParallelEnv``.

    Every step, each model picks its action on its own view (its own exploration noise; uniform random
    actions before its ``learning_starts``), the joint action steps the env once, each model stores its
    own transition and trains on its own schedule. Build the models on the views of
    :func:`~sb3_aen.multiagent.make_views` (or let :func:`~sb3_aen.multiagent.make_team` do it).

    :param env: a PettingZoo ``ParallelEnv`` whose agents have flat Box spaces; shared reward for a
        cooperative task. If it has ``shared_observation_space`` / ``shared_observation()``, the shared
        features are appended to every view.
    :param models: one SB3 off-policy model per agent (``{agent: model}``), each built on that agent's view.
    :param seed: seed of the env's first reset (the models are seeded by their own ``seed``).
    :param include_shared: whether the views include the env's shared features (must match how the models
        were built).
    :param verbose: 1 prints team-level messages (checkpoints, interruptions).
    """

    def __init__(
        self,
        env: Any,
        models: Mapping[str, BaseAlgorithm],
        seed: int | None = None,
        include_shared: bool = True,
        verbose: int = 0,
    ) -> None:
        self.env = env
        self.seed = seed
        self.include_shared = include_shared
        self.verbose = verbose
        self.specs: dict[str, AgentViewSpec] = make_view_specs(env, include_shared=include_shared)
        self.agents: list[str] = list(self.specs)
        self.models: dict[str, OffPolicyAlgorithm] = self._check_models(models)
        self._uses_shared = bool(self.specs[self.agents[0]].layout.shared)
        for agent, model in self.models.items():
            spec = self.specs[agent]
            model.env = AgentVecEnv(spec, self, model.observation_space, model.action_space)
            model.n_envs = 1
            sb3_rollout.detach_env(model)
        self.num_timesteps = 0
        self._episode_num = 0
        self._total_timesteps = 0
        self._last_joint_obs: dict[str, np.ndarray] | None = None
        self._last_shared: np.ndarray | None = None
        self._seed_pending = seed is not None
        self._stop = StopRequest()  # Ctrl-C / SIGTERM requests, while learn() runs
        self._stage: tuple[str, str | None] = ("start", None)
        self._t_start = time.time()
        self._logger = _TeamLogger(self)

    # -- validation ----------------------------------------------------------------------------------
    def _check_models(self, models: Mapping[str, BaseAlgorithm]) -> dict[str, OffPolicyAlgorithm]:
        if not isinstance(models, Mapping):
            raise TypeError(f"models must be a dict {{agent: model}}, got {type(models).__name__}")
        missing = [a for a in self.agents if a not in models]
        extra = [a for a in models if a not in self.specs]
        if missing or extra:
            raise ValueError(
                f"models must have exactly one model per agent of the env {self.agents}: "
                f"missing {missing}, extra (unknown agents) {extra}"
            )
        seen: dict[int, str] = {}
        for agent in self.agents:
            if id(models[agent]) in seen:
                raise ValueError(f"agents {seen[id(models[agent])]!r} and {agent!r} share one model object; give each its own")
            seen[id(models[agent])] = agent
            self._check_model(agent, models[agent])
        return {agent: cast(OffPolicyAlgorithm, models[agent]) for agent in self.agents}  # _check_model: off-policy

    def _check_model(self, agent: str, model: BaseAlgorithm) -> None:
        if isinstance(model, OnPolicyAlgorithm):
            raise TypeError(
                f"agent {agent!r}: {type(model).__name__} is an on-policy algorithm, which the Coordinator does not "
                "support (it drives SB3's off-policy loop: replay buffer, train_freq). Use an off-policy algorithm "
                "such as AENTD3, TD3, SAC, TQC or DDPG."
            )
        if not isinstance(model, OffPolicyAlgorithm):
            raise TypeError(
                f"agent {agent!r}: expected an SB3 OffPolicyAlgorithm (AENTD3, TD3, SAC, ...), got {type(model).__name__}"
            )
        spec = self.specs[agent]
        if model.observation_space != spec.observation_space:
            raise ValueError(
                f"agent {agent!r}: the model's observation space {model.observation_space} does not match its view "
                f"{spec.observation_space} (own obs, then partners {list(spec.partners)}"
                f"{', then shared features' if spec.layout.shared else ''}). Build the model on "
                f"make_views(env)[{agent!r}]" + ("" if self.include_shared else " with include_shared=False")
            )
        if model.action_space != spec.action_space:
            raise ValueError(
                f"agent {agent!r}: the model's action space {model.action_space} does not match the env's "
                f"action space for that agent {spec.action_space}"
            )
        if getattr(model, "n_envs", 1) != 1:
            raise ValueError(f"agent {agent!r}: the model was built on {model.n_envs} envs; a team model uses one")
        layout = getattr(model, "observation_layout", None)
        if layout is not None and ObservationLayout.coerce(layout) != spec.layout:
            raise ValueError(
                f"agent {agent!r}: the model's observation_layout {ObservationLayout.coerce(layout).to_dict()} "
                f"does not match its view's layout {spec.layout.to_dict()}"
            )
        partner_space = getattr(model, "partner_action_space", None)
        if partner_space is not None and partner_space != spec.partner_action_space:
            raise ValueError(
                f"agent {agent!r}: the model's partner_action_space {partner_space} does not match the partners' "
                f"actions {list(spec.partners)} in the env {spec.partner_action_space}"
            )

    @property
    def uses_shared_features(self) -> bool:
        """Whether the agents' views include the env's shared features (the env has some and ``include_shared``).

        Then every observation a model sees ends with ``env.shared_observation()``: an evaluation loop on its
        own env passes that as ``predict(..., shared_obs=...)``.
        """
        return self._uses_shared

    # -- the SB3 "model" face that team-level callbacks see --------------------------------------------
    @property
    def logger(self) -> Logger:
        """Team logger: records go to every agent's logger (used by team-level callbacks)."""
        return self._logger

    def get_env(self) -> Any:
        """The joint PettingZoo env (``training_env`` of team-level callbacks)."""
        return self.env

    # -- views ----------------------------------------------------------------------------------------
    def _shared_now(self, env: Any = None) -> np.ndarray | None:
        if not self._uses_shared:
            return None
        return np.asarray((env if env is not None else self.env).shared_observation(), dtype=np.float32)

    def _current_view(self, agent: str) -> np.ndarray:
        if self._last_joint_obs is None:
            raise RuntimeError(
                f"agent {agent!r}'s model belongs to a Coordinator, which has not started an episode yet: "
                "train the team with coordinator.learn() instead of model.learn()"
            )
        return self.specs[agent].observation(self._last_joint_obs, self._last_shared)

    def _reset_env(self) -> None:
        seed = self.seed if self._seed_pending else None
        if seed is not None:
            # The models' gradient steps draw from the global numpy / torch generators (replay sampling,
            # target smoothing noise), so a seeded team also seeds those when its first episode starts:
            # the same seed then gives bit-identical weights however the teams were built.
            set_random_seed(seed)
        self._seed_pending = False
        obs, _ = self.env.reset(seed=seed)
        self._check_joint(obs, "reset")
        self._last_joint_obs = obs
        self._last_shared = self._shared_now()

    def _check_joint(self, obs: Mapping[str, Any], where: str) -> None:
        missing = [a for a in self.agents if a not in obs]
        if missing:
            raise RuntimeError(
                f"env.{where}() returned no observation for agents {missing}; the coordinator needs every agent "
                "in every step (agents may only leave together, at the end of an episode)"
            )

    # -- training ---------------------------------------------------------------------------------------
    def learn(
        self,
        total_timesteps: int,
        callback: Any = None,
        log_interval: int = 4,
        tb_log_name: str = "run",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        agent_callbacks: Mapping[str, Any] | None = None,
        checkpoint_dir: str | os.PathLike | None = None,
    ) -> Coordinator:
        """Train all agents together for ``total_timesteps`` joint env steps.

        :param total_timesteps: joint env steps to run (each agent's ``num_timesteps`` advances by as many).
        :param callback: team-level callback(s): SB3 ``BaseCallback`` objects (or a list, or a function of
            ``(locals, globals)``) whose ``model`` is this coordinator; ``self.num_timesteps`` counts joint
            steps and ``self.locals`` holds the joint step (``joint_obs``, ``joint_actions``, ``rewards``,
            ``terminations``, ``truncations``, ``infos``, ``new_joint_obs``, ``done``). Returning ``False``
            stops the team. See :class:`TeamEvalCallback`, :class:`TeamCheckpointCallback`.
        :param log_interval: each agent dumps its logs every ``log_interval`` episodes (as in SB3).
        :param tb_log_name: TensorBoard run name; each agent logs to ``<tb_log_name>_<agent>`` under its
            own ``tensorboard_log`` folder.
        :param reset_num_timesteps: ``False`` continues counting (and logging) where the team stopped, e.g.
            after :meth:`load`.
        :param progress_bar: show one progress bar of joint steps (tqdm/rich, like SB3's).
        :param agent_callbacks: ``{agent: callback(s)}``: ordinary SB3 callbacks of each agent's model
            (``CheckpointCallback``, ``StopTrainingOnMaxEpisodes``, ...). If any of them stops its model,
            the whole team stops. Their ``locals`` are SB3's plus ``joint_actions`` (every agent's executed
            action); a model with an AEN also gets an :class:`~sb3_aen.multiagent.AENErrorCallback`.
        :param checkpoint_dir: on Ctrl-C / SIGTERM the team finishes the current joint step, saves itself
            here with replay buffers (see :meth:`save`) and raises :class:`TrainingInterrupted`.
        :return: this coordinator.
        """
        if total_timesteps < 0:
            raise ValueError(f"total_timesteps must be >= 0, got {total_timesteps}")
        agent_callbacks = dict(agent_callbacks or {})
        unknown = [a for a in agent_callbacks if a not in self.models]
        if unknown:
            raise ValueError(f"agent_callbacks names unknown agents {unknown}; the team's agents are {self.agents}")

        if reset_num_timesteps:
            self.num_timesteps = 0
            self._episode_num = 0
        self._total_timesteps = self.num_timesteps + int(total_timesteps)
        if reset_num_timesteps or self._last_joint_obs is None:
            self._reset_env()
            for model in self.models.values():
                # SB3's _setup_learn then calls model.env.reset(), i.e. this agent's view of the fresh episode.
                sb3_rollout.forget_observation(model)

        states = self._setup_agents(int(total_timesteps), agent_callbacks, reset_num_timesteps, tb_log_name, log_interval)
        team_cb = self._init_team_callback(callback, progress_bar)
        team_cb.on_training_start(
            {"self": self, "total_timesteps": self._total_timesteps, "callback": team_cb, "log_interval": log_interval},
            globals(),
        )
        team_cb.on_rollout_start()

        # Ctrl-C / SIGTERM: the team finishes the joint step (no model is left half-updated), then saves
        # (sb3_aen.common.interrupts: the one interrupt path of every learner).
        with StopRequest() as self._stop:
            try:
                self._run(states, team_cb, log_interval)
            except BaseException:
                # Stop cleanly: the env is mid-episode and partial rollouts are open, so the next learn() starts
                # a fresh episode; the progress bar is closed; the original error propagates unchanged.
                self._last_joint_obs = None
                self._close_progress_bars(team_cb)
                raise
            self._finish(states, team_cb)
            if self._stop.requested:
                self._raise_interrupted(checkpoint_dir)
        return self

    def _setup_agents(
        self, total_timesteps: int, agent_callbacks: dict, reset_num_timesteps: bool, tb_log_name: str, log_interval: int
    ) -> dict[str, _AgentState]:
        """Each model's own ``_setup_learn`` (counters, logger, its callbacks), then its ``on_training_start``."""
        states: dict[str, _AgentState] = {}
        for agent, model in self.models.items():
            callback = self._with_diagnostics(agent, agent_callbacks.get(agent))
            total_i, cb = sb3_rollout.setup_learn(model, total_timesteps, callback, reset_num_timesteps,
                                                  f"{tb_log_name}_{agent}")
            states[agent] = _AgentState(cb)
            cb.on_training_start({"self": model, "total_timesteps": total_i, "callback": cb, "log_interval": log_interval},
                                 globals())
        return states

    def _with_diagnostics(self, agent: str, callback: Any) -> Any:
        """The agent's own callbacks plus the team's diagnostics of it (``aen/mse_vs_true`` for a model with an AEN)."""
        if not has_aen(self.models[agent]):
            return callback
        if callback is None:
            callbacks = []
        elif isinstance(callback, list):
            callbacks = list(callback)
        elif isinstance(callback, BaseCallback):
            callbacks = [callback]
        else:  # a function of (locals, globals), as SB3 accepts
            callbacks = [ConvertCallback(callback)]
        return [*callbacks, AENErrorCallback(self.specs[agent])]

    @staticmethod
    def _finish(states: dict[str, _AgentState], team_cb: BaseCallback) -> None:
        for st in states.values():
            if st.rollout_open:
                st.callback.on_rollout_end()
                st.rollout_open = False
        team_cb.on_rollout_end()
        for st in states.values():
            st.callback.on_training_end()
        team_cb.on_training_end()

    def _raise_interrupted(self, checkpoint_dir: str | os.PathLike | None) -> None:
        def save() -> Path | None:
            if checkpoint_dir is None:
                return None
            path = self.save(checkpoint_dir, include_replay_buffers=True)
            if self.verbose:
                print(f"Coordinator: interrupted; checkpoint saved to {path}")
            return path

        raise interrupted(self._stop, save)

    def _init_team_callback(self, callback: Any, progress_bar: bool) -> BaseCallback:
        if isinstance(callback, Mapping):
            raise TypeError("callback= takes team-level callbacks; pass per-agent callbacks as agent_callbacks={agent: ...}")
        if isinstance(callback, list):
            callback = CallbackList(callback)
        elif callback is None:
            callback = CallbackList([])
        elif not isinstance(callback, BaseCallback):
            callback = ConvertCallback(callback)
        if progress_bar:
            callback = CallbackList([callback, TeamProgressBarCallback()])
        callback.init_callback(self)  # type: ignore[arg-type]
        return callback

    @staticmethod
    def _close_progress_bars(callback: BaseCallback) -> None:
        todo = [callback]
        while todo:
            cb = todo.pop()
            if isinstance(cb, TeamProgressBarCallback) and getattr(cb, "pbar", None) is not None:
                cb.pbar.close()
            todo.extend(getattr(cb, "callbacks", []))
            inner = getattr(cb, "callback", None)  # an EventCallback's
            if inner is not None:
                todo.append(inner)

    _STAGES = {
        "act": "agent {agent!r} ({algo}) was choosing its action",
        "env": "env.step() was running",
        "reset": "env.reset() was running",
        "store": "agent {agent!r} ({algo}) was storing its transition (or its callbacks were running)",
        "team": "a team callback was running",
        "train": "agent {agent!r} ({algo}) was training",
    }

    def _describe_stage(self) -> str:
        kind, agent = self._stage
        algo = type(self.models[agent]).__name__ if agent is not None else ""
        what = self._STAGES.get(kind, "the team was starting").format(agent=agent, algo=algo)
        return f"sb3_aen.Coordinator.learn stopped the team at joint step {self.num_timesteps}, while {what}"

    def _run(self, states: dict[str, _AgentState], team_cb: BaseCallback, log_interval: int | None) -> None:
        """The lock-step loop: SB3's ``collect_rollouts`` body, run for all models around one env step."""
        self._t_start = time.time()
        self._stage = ("start", None)
        try:
            while self.num_timesteps < self._total_timesteps:
                joint_obs, shared = self._last_joint_obs, self._last_shared
                joint_actions, buffer_actions = {}, {}
                for agent in self.agents:
                    joint_actions[agent], buffer_actions[agent] = self._act(agent, states[agent])
                step = self._step_env(joint_actions)
                keep_going = True
                for agent in self.agents:
                    keep_going &= self._record(agent, states[agent], step, joint_actions, buffer_actions[agent], log_interval)
                self._stage = ("team", None)
                team_cb.update_locals({"self": self, "joint_obs": joint_obs, "shared": shared, "joint_actions": joint_actions,
                                       **step.locals()})
                keep_going &= bool(team_cb.on_step())
                if not keep_going:
                    return
                for agent in self.agents:
                    self._maybe_train(agent, states[agent])
                if self._stop.requested:
                    return
        except Exception as exc:
            _note(exc, self._describe_stage())
            raise

    def _act(self, agent: str, st: _AgentState) -> tuple[np.ndarray, np.ndarray]:
        """The model picks its action on its own view (its noise; random before ``learning_starts``)."""
        model = self.models[agent]
        self._stage = ("act", agent)
        if not st.rollout_open:
            # SB3 switches to eval mode at each rollout start. That recursive module walk is the loop's
            # largest fixed cost, and predict() (used by _sample_action from learning_starts on) does the
            # same walk again, so do it here only when this step's action will not come from predict().
            will_predict = model.num_timesteps >= model.learning_starts or (model.use_sde and model.use_sde_at_warmup)
            if model.policy.training and not will_predict:
                model.policy.set_training_mode(False)
            st.steps = st.episodes = 0
            if model.use_sde:
                model.actor.reset_noise(1)  # type: ignore[operator]
            st.callback.on_rollout_start()
            st.rollout_open = True
        if model.use_sde and model.sde_sample_freq > 0 and st.steps % model.sde_sample_freq == 0:
            model.actor.reset_noise(1)  # type: ignore[operator]
        action, buffer_action = sb3_rollout.sample_action(model)
        return action[0], buffer_action

    def _step_env(self, joint_actions: dict[str, np.ndarray]) -> _JointStep:
        """Step the joint env once; on the end of an episode reset it (the next observation is the reset's)."""
        self._stage = ("env", None)
        new_obs, rewards, terms, truncs, infos = self.env.step(joint_actions)
        self.num_timesteps += 1
        self._check_joint(new_obs, "step")
        done = any(terms.get(a, False) or truncs.get(a, False) for a in self.agents)
        final_shared = self._shared_now()
        if done:
            self._episode_num += 1
            self._stage = ("reset", None)
            self._reset_env()
        else:
            self._last_joint_obs, self._last_shared = new_obs, final_shared
        return _JointStep(new_obs, final_shared, rewards, terms, truncs, infos, done,
                          self._last_joint_obs, self._last_shared)  # type: ignore[arg-type]

    def _record(
        self,
        agent: str,
        st: _AgentState,
        step: _JointStep,
        joint_actions: dict[str, np.ndarray],
        buffer_action: np.ndarray,
        log_interval: int | None,
    ) -> bool:
        """One agent's share of SB3's step bookkeeping, in SB3's order; False if its callbacks stop it."""
        model, spec = self.models[agent], self.specs[agent]
        self._stage = ("store", agent)
        reward = float(step.rewards.get(agent, 0.0))
        st.ep_return += reward
        st.ep_len += 1
        info = dict(step.infos.get(agent, {}))
        new_obs = spec.observation(step.next_obs, step.next_shared)[None]
        if step.done:
            info["terminal_observation"] = spec.observation(step.obs, step.shared)
            # An agent whose episode ended only because the team's did is cut off, not terminal.
            info["TimeLimit.truncated"] = not bool(step.terminations.get(agent, False))
            info["episode"] = {"r": round(st.ep_return, 6), "l": st.ep_len, "t": round(time.time() - self._t_start, 6)}
            st.ep_return, st.ep_len = 0.0, 0
        dones = np.array([step.done])
        rewards = np.array([reward], dtype=np.float32)

        model.num_timesteps += 1
        st.steps += 1
        st.callback.update_locals(
            {
                "self": model,
                "env": model.env,
                "actions": joint_actions[agent][None],
                "joint_actions": joint_actions,  # every agent's executed action: what only the team knows
                "buffer_actions": buffer_action,
                "new_obs": new_obs,
                "rewards": rewards,
                "dones": dones,
                "infos": [info],
                "num_collected_steps": st.steps,
                "num_collected_episodes": st.episodes,
                "callback": st.callback,
            }
        )
        if not st.callback.on_step():
            # As in SB3: a stopping callback ends the rollout before the transition is stored.
            return False
        sb3_rollout.store_step(model, buffer_action, new_obs, rewards, dones, [info])
        if step.done:
            st.episodes += 1
            sb3_rollout.end_episode(model, log_interval)
        return True

    def _maybe_train(self, agent: str, st: _AgentState) -> None:
        """Train when the model's rollout is complete (its train_freq), past its learning_starts, as SB3 does."""
        model = self.models[agent]
        if not sb3_rollout.rollout_complete(model, st.steps, st.episodes):
            return
        st.callback.on_rollout_end()
        st.rollout_open = False
        if model.num_timesteps > 0 and model.num_timesteps > model.learning_starts:
            gradient_steps = model.gradient_steps if model.gradient_steps >= 0 else st.steps
            if gradient_steps > 0:
                self._stage = ("train", agent)
                model.train(batch_size=model.batch_size, gradient_steps=gradient_steps)

    # -- demonstrations -------------------------------------------------------------------------------------
    def add_demonstrations(self, demonstrations: Any) -> int:
        """Pre-fill every model's replay buffer with recorded team episodes (a folder written by ``sb3-aen record``,
        a Minari dataset id, or :class:`~sb3_aen.multiagent.demonstrations.Demonstrations`); refused with one line
        if their agents or spaces are not this env's. See :func:`~sb3_aen.multiagent.demonstrations.add_to_team`.

        :return: the transitions added per agent.
        """
        from sb3_aen.multiagent.demonstrations import add_to_team  # cycle: demonstrations' team callback reads a Coordinator

        return add_to_team(self, demonstrations)

    # -- inference --------------------------------------------------------------------------------------
    def predict(
        self,
        joint_obs: Mapping[str, Any],
        deterministic: bool = True,
        shared_obs: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """Joint action for a joint observation; each agent acts only on its own view.

        :param joint_obs: ``{agent: observation}`` (one step, or batches stacked along axis 0).
        :param deterministic: use the deterministic policy (no exploration noise / sampling).
        :param shared_obs: the env's shared features for this observation, if the views include them;
            ``None`` reads ``env.shared_observation()`` of the coordinator's env.
        :return: ``{agent: action}``.
        """
        missing = [a for a in self.agents if a not in joint_obs]
        extra = [a for a in joint_obs if a not in self.specs]
        if missing or extra:
            raise ValueError(f"predict(): joint_obs is missing agents {missing} / has unknown agents {extra}")
        if self._uses_shared and shared_obs is None:
            shared_obs = self._shared_now()
        actions = {}
        for agent in self.agents:
            x = self.specs[agent].observation(joint_obs, shared_obs)
            actions[agent], _ = self.models[agent].predict(x, deterministic=deterministic)
        return actions

    # -- persistence: the format is sb3_aen.multiagent.team_checkpoint's ----------------------------------------
    def save(self, path: str | os.PathLike, include_replay_buffers: bool = False) -> Path:
        """Save the team: one ordinary SB3 zip per agent plus ``manifest.json`` (and replay buffers if asked).

        The checkpoint is written to a temporary folder next to ``path`` and renamed into place, so ``path`` is
        never half-written: it is either the previous complete checkpoint or the new one.

        :param path: the checkpoint folder (replaced if it exists).
        :param include_replay_buffers: also save each model's replay buffer (needed for an exact resume).
        :return: the checkpoint folder.
        """
        return team_checkpoint.save_team(
            path,
            self.models,
            partners={a: list(s.partners) for a, s in self.specs.items()},
            layouts={a: s.layout.to_dict() for a, s in self.specs.items()},
            include_shared=self.include_shared,
            num_timesteps=self.num_timesteps,
            episodes=self._episode_num,
            seed=self.seed,
            env=self.env,
            include_replay_buffers=include_replay_buffers,
        )

    @staticmethod
    def read_manifest(path: str | os.PathLike) -> dict[str, Any]:
        """Read and check a team checkpoint's ``manifest.json``."""
        return team_checkpoint.read_manifest(path)

    def set_random_seed(self, seed: int | None) -> None:
        """Seed the team from now on, as SB3's ``model.set_random_seed`` seeds one model: the global numpy / torch /
        random generators and agent k's action space (``seed + k``) at once, and the env at the next episode start.

        A loaded team is unseeded (its checkpoint holds no generator state); fine-tuning or resuming it after this
        gives the same result for the same checkpoint and seed. ``None``: leave everything as it is.
        """
        if seed is None:
            return
        self.seed = int(seed)
        set_random_seed(self.seed)
        for k, model in enumerate(self.models.values()):
            model.action_space.seed(self.seed + k)
        self._seed_pending = True

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        env: Any = None,
        device: str = "auto",
        load_replay_buffers: bool = True,
        custom_objects: dict[str, Any] | None = None,
        verbose: int = 0,
    ) -> Coordinator:
        """Restore a team saved by :meth:`save`; continue with ``learn(..., reset_num_timesteps=False)``.

        :param path: the checkpoint folder, or a shipped team's name (``"pretrained:aen_td3"``: its ``team/``).
        :param env: the joint env; ``None`` rebuilds it from the manifest's env factory and kwargs, if known.
        :param device: torch device of the loaded models.
        :param load_replay_buffers: load the replay buffers saved with the checkpoint (if any).
        :param custom_objects: passed to each model's ``load``.
        :param verbose: coordinator verbosity.
        :return: the restored coordinator.
        """
        if pretrained.is_pretrained_name(path):
            path = pretrained.path(str(path)) / "team"
        manifest, env, models = team_checkpoint.load_team(path, env, device, load_replay_buffers, custom_objects)
        team = cls(
            env, models, seed=manifest.get("seed"), include_shared=manifest.get("include_shared", True), verbose=verbose
        )
        # The checkpoint's env state is not saved, so a resumed run starts a new episode (seeded only on a
        # fresh team's first reset).
        team._seed_pending = False
        team.num_timesteps = int(manifest.get("num_timesteps", 0))
        team._episode_num = int(manifest.get("episodes", 0))
        return team
