"""How a centralized (joint) observation/action splits into the agents' parts, and back, for rl-zoo3 teams.

rl-zoo3 only knows single-learner gymnasium envs, so it hands a team the *centralized* view of a multi-agent
task: every agent's observation in ``possible_agents`` order, then the shared features (if any); the joint
action is every agent's action in the same order. That is the convention of
:class:`~sb3_aen.multiagent.CentralizedEnv` and of ``sb3_aen/TwoArmLift-v0``, written once in
:class:`sb3_aen.common.joint_view.JointView`. :class:`TeamStructure` is that joint view (derived from the
PettingZoo env behind the gymnasium env) plus what the zoo needs on top: checking a gymnasium env's
centralized spaces against it, and saving it in a team zip, so a loaded team can act without an env.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_aen.common.joint_view import JointView


def _box_to_dict(box: spaces.Box) -> dict[str, Any]:
    return {"low": box.low.tolist(), "high": box.high.tolist(), "dtype": str(box.dtype)}


def _box_from_dict(d: dict[str, Any]) -> spaces.Box:
    return spaces.Box(np.asarray(d["low"], dtype=d["dtype"]), np.asarray(d["high"], dtype=d["dtype"]), dtype=d["dtype"])


class TeamStructure(JointView):
    """The agents of a multi-agent task and the sizes of their parts of the joint observation and action.

    A :class:`~sb3_aen.common.joint_view.JointView` (``from_parallel_env``, the joint spaces, ``split_observation``,
    ``join_actions``, ``action_slices``...) that can check a centralized env and be saved in a team zip.

    :param agents: agent names, in the order their parts appear in the joint observation and action.
    :param observation_spaces: each agent's own observation space.
    :param action_spaces: each agent's action space.
    :param shared_space: the shared features appended to the joint observation (``None``: none).
    """

    def check_centralized(self, observation_space: Any, action_space: Any, what: str) -> None:
        """Raise ``ValueError`` unless ``what``'s spaces are the joint spaces this structure describes."""
        sizes = ", ".join(
            f"{a}: obs {self.observation_spaces[a].shape[0]} / act {self.action_spaces[a].shape[0]}" for a in self.agents
        )
        shared = f", shared {self.shared_space.shape[0]}" if self.shared_space is not None else ""
        expected_obs, expected_act = self.joint_observation_space(), self.joint_action_space()
        for name, got, expected in (("observation", observation_space, expected_obs), ("action", action_space, expected_act)):
            if not isinstance(got, spaces.Box) or got.shape != expected.shape:
                raise ValueError(
                    f"{what}: its {name} space {got} is not the joint {name} of its agents ({sizes}{shared}); the "
                    f"centralized view must concatenate the agents' parts in {list(self.agents)} order"
                    + (", then the shared features" if name == "observation" and shared else "")
                    + " (a gymnasium wrapper that changes the observation cannot be used with a team)"
                )
            if not (np.allclose(got.low, expected.low) and np.allclose(got.high, expected.high)):
                raise ValueError(
                    f"{what}: its {name} bounds differ from the agents' joint {name} bounds ({list(self.agents)} order)"
                )

    # -- persistence --------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "agents": list(self.agents),
            "observation_spaces": {a: _box_to_dict(s) for a, s in self.observation_spaces.items()},
            "action_spaces": {a: _box_to_dict(s) for a, s in self.action_spaces.items()},
            "shared_space": _box_to_dict(self.shared_space) if self.shared_space is not None else None,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TeamStructure:
        return cls(
            tuple(d["agents"]),
            {a: _box_from_dict(s) for a, s in d["observation_spaces"].items()},
            {a: _box_from_dict(s) for a, s in d["action_spaces"].items()},
            _box_from_dict(d["shared_space"]) if d.get("shared_space") else None,
        )

    def same_as(self, other: TeamStructure) -> bool:
        if self.agents != other.agents or (self.shared_space is None) != (other.shared_space is None):
            return False
        if self.shared_space is not None and self.shared_space != other.shared_space:
            return False
        return all(
            self.observation_spaces[a] == other.observation_spaces[a] and self.action_spaces[a] == other.action_spaces[a]
            for a in self.agents
        )
