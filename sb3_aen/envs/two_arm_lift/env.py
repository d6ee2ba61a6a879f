"""PettingZoo ``ParallelEnv`` of the two-arm lift (agents ``"left"`` and ``"right"``).

Bad input raises ``ValueError`` naming the problem: a missing or unknown agent, an action of the wrong
shape, NaN/inf, stepping after the episode ended, an unknown backend. Finite actions outside
``[-0.04, 0.04]`` are **clipped** to the bounds (what SB3 does with its own actions anyway) and
reported with ``infos[agent]["action_clipped"] = True``.
"""

from __future__ import annotations

import copy
import hashlib
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sb3_aen.envs.two_arm_lift.forces import HandleForces
from sb3_aen.envs.two_arm_lift.mujoco_backend import MujocoBackend
from sb3_aen.envs.two_arm_lift.physics import PotProperties
from sb3_aen.envs.two_arm_lift.render import FrameRenderer
from sb3_aen.envs.two_arm_lift.robosuite_backend import RobosuiteBackend  # robosuite itself loads when one is built
from sb3_aen.envs.two_arm_lift.starts import StartBank
from sb3_aen.envs.two_arm_lift.task import (
    ACTUATED_JOINTS,
    AGENTS,
    MAX_JOINT_SPEED,
    StepOutcome,
    TwoArmLiftConfig,
    evaluate_step,
    tilt_from_quat,
    validate_delta,
    validate_force_limit,
)


def _make_backend(cfg: TwoArmLiftConfig):
    settings: dict[str, Any] = dict(physics=cfg.physics_settings, grip=cfg.grip_settings)
    if cfg.backend == "mujoco":
        backend = MujocoBackend(cfg.control_freq, **settings)
        if cfg.randomize_ranges:  # per-episode changes to the model: this env needs its own copy
            backend.model = copy.deepcopy(backend.model)
        return backend
    return RobosuiteBackend(cfg.control_freq, **settings)


class TwoArmLiftParallelEnv(ParallelEnv):
    """Two UR5e arms lift a pot together, each controlling 3 joint velocities of its own arm.

    Observation of each agent: its arm's 6 joint angles (rad), ``Box(6,)`` float32, in the order
    shoulder_pan, shoulder_lift, elbow, wrist_1, wrist_2, wrist_3. Action of each agent: velocities
    (rad/s) of shoulder_lift, elbow and wrist_1, ``Box(3,)`` in ``[-0.04, 0.04]``; the other three
    joints are held. The reward is shared. See :mod:`sb3_aen.envs.two_arm_lift.task` for the reward,
    termination and success definitions, and ``docs/two_arm_lift.md``.

    All keyword arguments are those of :class:`~sb3_aen.envs.two_arm_lift.task.TwoArmLiftConfig`.
    """

    metadata = {"name": "two_arm_lift_v0", "render_modes": ["rgb_array"], "render_fps": 4, "is_parallelizable": True}
    possible_agents = list(AGENTS)

    def __init__(self, **kwargs: Any) -> None:
        # Recorded so that a team checkpoint's manifest can rebuild this env (Coordinator.load without env=).
        self.init_kwargs: dict[str, Any] = dict(kwargs)
        known = set(TwoArmLiftConfig.__dataclass_fields__) - {"extra"}
        extra = {k: kwargs.pop(k) for k in list(kwargs) if k not in known}
        self.config = TwoArmLiftConfig(**kwargs, extra=extra)
        self.metadata = {**type(self).metadata, "render_fps": self.config.control_freq}
        self.render_mode = self.config.render_mode
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self.backend = _make_backend(self.config)
        index = self.backend.index
        joint_range = self.backend.model.jnt_range[index.arm_joint[0]]
        self._observation_space = spaces.Box(
            low=joint_range[:, 0].astype(np.float32), high=joint_range[:, 1].astype(np.float32), dtype=np.float32
        )
        self._action_space = spaces.Box(-MAX_JOINT_SPEED, MAX_JOINT_SPEED, shape=(len(ACTUATED_JOINTS),), dtype=np.float32)
        self.shared_observation_space: spaces.Box | None = None
        names = self.config.shared_feature_names
        if names:
            bounds = {"height": (-10.0, 10.0), "tilt": (0.0, np.pi), "gap": (-100.0, 100.0)}
            self.shared_observation_space = spaces.Box(
                low=np.array([bounds[n][0] for n in names], dtype=np.float32),
                high=np.array([bounds[n][1] for n in names], dtype=np.float32),
                dtype=np.float32,
            )
        self.start_bank = None
        if self.config.init_noise > 0:
            scene = hashlib.sha256(self.backend.scene_xml.encode()).hexdigest()
            key = f"{scene}|{self.config.control_freq}|{self.config.physics_settings}|{self.config.grip_settings}"
            self.start_bank = StartBank(self.backend, self.config.init_noise, key, bank=self.config.start_bank)
        self.pot = PotProperties(self.backend.model, index.pot_body)
        self.handle_forces = HandleForces(self.backend.model, self.backend.data, index.pot_body)
        self._start_rng = np.random.default_rng(self.config.seed)
        self.start_index: int | None = None  # which start of the bank the current episode began from
        self.scales = {"mass": 1.0, "friction": 1.0}
        self.backend.reset()
        self.d0 = index.gripper_distance(self.backend.data)
        self._steps = 0
        self._last_observations: dict[str, np.ndarray] = {}
        self._renderer: FrameRenderer | None = None
        if self.config.seed is not None:
            self._observation_space.seed(self.config.seed)
            self._action_space.seed(self.config.seed)

    # -- configuration --------------------------------------------------------------------------------
    @property
    def delta(self) -> float:
        """Safety limit (m) on ``|d_t - d_0|``; may be changed on a live env, e.g. for fine-tuning."""
        return self.config.delta

    @delta.setter
    def delta(self, value: float) -> None:
        self.set_delta(value)

    def set_delta(self, value: float) -> None:
        """Change the safety limit (m); takes effect from the next step. ``ValueError`` unless > 0."""
        self.config.delta = validate_delta(value)

    @property
    def force_limit(self) -> float | None:
        """Handle-force limit (N, or None: none); may be changed on a live env, e.g. for fine-tuning."""
        return self.config.force_limit

    @force_limit.setter
    def force_limit(self, value: float | None) -> None:
        self.set_force_limit(value)

    def set_force_limit(self, value: float | None) -> None:
        """Change the handle-force limit (N; None removes it); takes effect from the next step."""
        self.config.force_limit = validate_force_limit(value)

    @property
    def unwrapped(self) -> TwoArmLiftParallelEnv:
        return self

    @property
    def model(self):
        """The backend's compiled MuJoCo model (read-only use: kinematics, scripted controllers)."""
        return self.backend.model

    # -- spaces ---------------------------------------------------------------------------------------
    # the same space object on every call (PettingZoo's API test checks it; seeding relies on it)
    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent_name(agent)
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:
        self._check_agent_name(agent)
        return self._action_space

    def _check_agent_name(self, agent: str) -> None:
        if agent not in AGENTS:
            raise ValueError(f"unknown agent {agent!r}; agents are {list(AGENTS)}")

    # -- measurements ---------------------------------------------------------------------------------
    def _observations(self) -> dict[str, np.ndarray]:
        angles = self.backend.index.arm_angles(self.backend.data).astype(np.float32)
        low, high = self._observation_space.low, self._observation_space.high
        return {agent: np.clip(angles[i], low, high) for i, agent in enumerate(AGENTS)}

    @property
    def shared_feature_names(self) -> tuple[str, ...]:
        """Names of the shared features, in order (see :data:`~sb3_aen.envs.two_arm_lift.task.SHARED_FEATURES`)."""
        return self.config.shared_feature_names

    def shared_observation(self) -> np.ndarray:
        """Shared features (float32), by default ``[pot height (m), tilt (rad)]``; only with ``shared_features``."""
        if self.shared_observation_space is None:
            raise ValueError("shared features are off; make the env with shared_features=True")
        data, index = self.backend.data, self.backend.index
        height, tilt, _ = self._measure()
        values = {"height": height, "tilt": tilt}
        if "gap" in self.config.shared_feature_names:
            values["gap"] = (index.gripper_distance(data) - self.d0) / self.config.delta
        return np.array([values[n] for n in self.config.shared_feature_names], dtype=np.float32)

    def _measure(self) -> tuple[float, float, float]:
        data, index = self.backend.data, self.backend.index
        self._last_measure = (
            index.pot_height(data),
            tilt_from_quat(index.pot_quat(data)),
            abs(index.gripper_distance(data) - self.d0),
        )
        return self._last_measure

    def state(self) -> np.ndarray:
        """Global state: both arms' joint angles (12, rad), pot height (m) and tilt (rad)."""
        height, tilt, _ = self._measure()
        angles = self.backend.index.arm_angles(self.backend.data).ravel()
        return np.concatenate([angles, [height, tilt]]).astype(np.float32)

    # -- episode --------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Restore a grasped start (milliseconds); ``options`` is accepted and ignored.

        With ``init_noise=0`` every episode starts from the nominal grasp and ``seed`` only seeds the spaces'
        samplers. With perturbed starts, ``reset(seed=s)`` starts from start ``s % 256`` of the bank (same
        seed, same start) and reseeds the draws of later unseeded resets; with ``randomize``, the seed also
        fixes the episode's pot mass / friction scales. ``infos`` report ``start_index`` and the scales.
        """
        if seed is not None:
            self._observation_space.seed(seed)
            self._action_space.seed(seed)
            self._start_rng = np.random.default_rng(seed)
        state = None
        self.start_index = None
        if self.start_bank is not None:
            n = len(self.start_bank)
            self.start_index = int(seed % n) if seed is not None else int(self._start_rng.integers(n))
            state = self.start_bank[self.start_index]
        if self.config.randomize_ranges:
            self.scales = {k: float(self._start_rng.uniform(*self.config.randomize_ranges.get(k, (1.0, 1.0))))
                           for k in ("mass", "friction")}
            self.pot.scale(**self.scales)
        self.backend.reset(state)
        self.d0 = self.backend.index.gripper_distance(self.backend.data)
        self.agents = list(AGENTS)
        self._steps = 0
        height, tilt, dev = self._measure()
        info = {"pot_height": height, "tilt": tilt, "tilt_deg": float(np.degrees(tilt)), "gripper_dist_dev": dev,
                "start_index": self.start_index, "pot_mass_scale": self.scales["mass"],
                "pot_friction_scale": self.scales["friction"]}
        self._last_observations = self._observations()
        return {a: o.copy() for a, o in self._last_observations.items()}, {agent: dict(info) for agent in AGENTS}

    def _validate_actions(self, actions: Mapping[str, Any]) -> tuple[np.ndarray, dict[str, bool]]:
        if not self.agents:
            raise ValueError("the episode has ended (terminated or truncated); call reset() before step()")
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.agents]
        if missing or unknown:
            parts = [f"missing actions for {missing}"] if missing else []
            parts += [f"unknown agents {unknown}"] if unknown else []
            raise ValueError(f"{'; '.join(parts)}; expected exactly {self.agents}")
        velocities = np.zeros((2, 6))
        clipped = {}
        for i, agent in enumerate(AGENTS):
            raw = np.asarray(actions[agent])
            if raw.dtype.kind not in "iuf":  # strings, bools, objects: refused rather than converted
                raise ValueError(f"action for {agent!r} is not numeric: {actions[agent]!r}")
            a = raw.astype(np.float64)
            if a.shape != self._action_space.shape:
                raise ValueError(
                    f"action for {agent!r} has shape {a.shape}; expected {self._action_space.shape} "
                    "(shoulder_lift, elbow, wrist_1 velocities in rad/s)"
                )
            if not np.all(np.isfinite(a)):
                raise ValueError(f"action for {agent!r} contains NaN or inf: {a.tolist()}")
            c = np.clip(a, -MAX_JOINT_SPEED, MAX_JOINT_SPEED)
            clipped[agent] = bool(np.any(c != a))
            velocities[i, list(ACTUATED_JOINTS)] = c
        return velocities, clipped

    def step(self, actions: Mapping[str, Any]):
        velocities, clipped = self._validate_actions(actions)
        stable = self.backend.step(velocities)
        self._steps += 1
        if not stable:
            return self._end_unstable(clipped)
        height, tilt, dev = self._measure()
        force = self.handle_forces.read()
        norms = np.linalg.norm(force, axis=1)
        out: StepOutcome = evaluate_step(self.config, pot_height=height, tilt=tilt, gripper_dist_dev=dev, step=self._steps,
                                         handle_force=float(norms.max()))
        info: dict[str, Any] = {
            "handle_force": {agent: force[i].tolist() for i, agent in enumerate(AGENTS)},
            "handle_force_norm": {agent: float(norms[i]) for i, agent in enumerate(AGENTS)},
            "handle_force_max": float(norms.max()),
            "pot_height": height,
            "tilt": tilt,
            "tilt_deg": float(np.degrees(tilt)),
            "gripper_dist_dev": dev,
            "r_height": out.r_height,
            "r_angle": out.r_angle,
            "r_gap": out.r_gap,
            "safety_stop": out.safety_stop,
            "force_stop": out.force_stop,
            "sim_unstable": False,
            "step": self._steps,
        }
        if out.is_success is not None:
            info["is_success"] = out.is_success
        observations = self._observations()
        self._last_observations = observations
        observations = {a: o.copy() for a, o in observations.items()}
        agents = list(self.agents)
        rewards = dict.fromkeys(agents, out.reward)
        terminations = dict.fromkeys(agents, out.terminated)
        truncations = dict.fromkeys(agents, out.truncated)
        infos = {agent: {**info, "action_clipped": clipped[agent]} for agent in agents}
        if out.terminated or out.truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _end_unstable(self, clipped: dict[str, bool]):
        """The simulation diverged in this step (MuJoCo reset it, or its state is not finite): the episode
        ends here, truncated, flagged ``sim_unstable``; the observation is the last valid one and the reward
        0, and learners (``sb3_aen.TD3`` / ``AENTD3``) drop the transition instead of storing it."""
        agents = list(self.agents)
        self.agents = []
        height, tilt, dev = self._last_measure
        info = {"pot_height": height, "tilt": tilt, "tilt_deg": float(np.degrees(tilt)), "gripper_dist_dev": dev,
                "sim_unstable": True, "is_success": False, "safety_stop": False, "force_stop": False, "step": self._steps,
                "r_height": 0.0, "r_angle": 0.0, "r_gap": 0.0}
        observations = {a: o.copy() for a, o in self._last_observations.items()}
        return (
            observations,
            dict.fromkeys(agents, 0.0),
            dict.fromkeys(agents, False),
            dict.fromkeys(agents, True),
            {agent: {**info, "action_clipped": clipped[agent]} for agent in agents},
        )

    # -- rendering ------------------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """An RGB frame (H, W, 3) uint8 with ``render_mode="rgb_array"``; warns and returns None otherwise."""
        if self.render_mode is None:
            warnings.warn("render() called on an env made with render_mode=None; nothing rendered", stacklevel=2)
            return None
        if self._renderer is None:
            cfg = self.config
            self._renderer = FrameRenderer(self.backend.scene_xml, cfg.render_width, cfg.render_height, cfg.camera)
        return self._renderer.render(self.backend.data.qpos)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.backend.close()


def parallel_env(**kwargs: Any) -> TwoArmLiftParallelEnv:
    """Make the two-arm lift as a PettingZoo ``ParallelEnv``; keyword arguments as in
    :class:`~sb3_aen.envs.two_arm_lift.task.TwoArmLiftConfig` (``backend``, ``horizon``,
    ``control_freq``, ``delta``, ``shared_features``, ``success_height``, reward weights,
    ``render_mode``, ``seed``, ...)."""
    return TwoArmLiftParallelEnv(**kwargs)
