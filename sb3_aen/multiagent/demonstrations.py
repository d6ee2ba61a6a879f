"""Demonstrations: recorded team episodes, stored as a Minari dataset, that pre-fill every learner's replay buffer.

A user's task has no scripted lift; it may have teleoperated episodes, an older team, or a controller. They all
become the same thing here: :class:`Demonstrations`, per-agent observations, actions, rewards and episode ends,
with the env's shared features, recorded on a PettingZoo ``ParallelEnv``. From them each learner's transitions
are rebuilt on its own view (:func:`add_to_team`), exactly as the :class:`~sb3_aen.multiagent.Coordinator`
would have stored them had the team acted so itself: the view x, the action in SB3's rescaled units, the reward,
the episode end (a time limit is no terminal state), and, for an AEN learner, the a^o its AEN estimates at the
moment of storing (the estimate the online loop stores, Algorithm 1). The actor's behaviour-cloning term
(``actor_bc_weight``) then reads them like any other buffer action.

Producers: :func:`record_demonstrations` runs any policy (``{agent: obs} -> {agent: action}``: a scripted
controller, a trained team's ``predict``, a teleop callable) on the env; :class:`DemonstrationRecorder` is a
team callback that records what a team's own collection did (its warm-up included), which is how the tests
show that pre-filling is the online loop's bookkeeping. ``sb3-aen record`` is the command.

Why Minari: it is the Farama standard for offline RL data (the format D4RL moved to), readable without
sb3-aen. A team is stored as one Minari dataset whose observation space is a ``Dict`` of one ``Box`` per agent
plus ``"shared"`` (the env's shared features, if any) and whose action space is a ``Dict`` of one ``Box`` per
agent; Minari's scalar reward is the agents' mean (the centralized view's reward) and each agent's own reward,
termination and truncation are in ``infos`` (``reward``, ``terminated``, ``truncated``, one ``Dict`` entry
per agent, row 0 belonging to the reset as Minari does). Any Minari dataset of that shape can be read; ours
also carries the env's name and settings under the ``sb3_aen`` metadata key (shown when spaces differ).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback

from sb3_aen.common.buffers import AENReplayBuffer
from sb3_aen.common.joint_view import JointView

if TYPE_CHECKING:
    from sb3_aen.multiagent.coordinator import Coordinator

__all__ = [
    "DemoEpisode", "DemonstrationMismatch", "DemonstrationRecorder", "Demonstrations", "add_to_model", "add_to_team",
    "load_demonstrations", "record_demonstrations",
]

FORMAT = "sb3_aen.demonstrations"
FORMAT_VERSION = 1
SHARED_KEY = "shared"  # the shared features' entry in the dataset's observation Dict


class DemonstrationMismatch(ValueError):
    """The demonstrations were recorded on an env whose agents or spaces differ from the one they are used on."""


@dataclass
class DemoEpisode:
    """One recorded episode of T joint steps.

    :param observations: ``{agent: (T+1, obs_dim)}``: the reset's observation, then each step's.
    :param shared: ``(T+1, shared_dim)`` shared features at the same instants, or ``None``.
    :param actions: ``{agent: (T, act_dim)}`` in the env's units (what was sent to ``env.step``).
    :param rewards: ``{agent: (T,)}``.
    :param terminations: ``{agent: (T,)}`` booleans.
    :param truncations: ``{agent: (T,)}`` booleans.
    :param seed: the reset's seed, if one was given.
    """

    observations: dict[str, np.ndarray]
    shared: np.ndarray | None
    actions: dict[str, np.ndarray]
    rewards: dict[str, np.ndarray]
    terminations: dict[str, np.ndarray]
    truncations: dict[str, np.ndarray]
    seed: int | None = None

    def __len__(self) -> int:
        return len(next(iter(self.rewards.values())))

    @property
    def done(self) -> np.ndarray:
        """(T,) whether the team's episode ended at each step (any agent terminated or truncated)."""
        ends = [self.terminations[a] | self.truncations[a] for a in self.terminations]
        return np.logical_or.reduce(ends)


@dataclass
class Demonstrations:
    """Recorded team episodes and the joint view (agents, spaces, shared features) they were recorded on.

    :param view: agents in joint order with their observation and action spaces and the shared features' space.
    :param episodes: the episodes.
    :param meta: where they came from (``env``, ``env_kwargs``, ``producer``...); free-form, JSON-serialisable.
    """

    view: JointView
    episodes: list[DemoEpisode]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_transitions(self) -> int:
        """Transitions per agent (the buffer rows each learner gets)."""
        return sum(len(ep) for ep in self.episodes)

    @property
    def mean_return(self) -> float:
        """Mean over episodes of the agents' mean undiscounted return."""
        if not self.episodes:
            return float("nan")
        return float(np.mean([np.mean([ep.rewards[a].sum() for a in self.view.agents]) for ep in self.episodes]))

    def __repr__(self) -> str:
        return (f"Demonstrations({len(self.episodes)} episodes, {self.n_transitions} transitions, "
                f"agents {list(self.view.agents)}, producer {self.meta.get('producer', '?')!r})")

    def head(self, n_episodes: int) -> Demonstrations:
        """The first ``n_episodes`` episodes (a smaller dataset for a how-few-demos study)."""
        if not 1 <= n_episodes <= len(self.episodes):
            raise ValueError(f"head(n): n must be in 1..{len(self.episodes)}, got {n_episodes}")
        return Demonstrations(self.view, self.episodes[:n_episodes], {**self.meta, "episodes_of": len(self.episodes)})

    # -- checking ------------------------------------------------------------------------------------------------
    def check_env(self, env: Any, include_shared: bool = True) -> None:
        """Refuse (one line naming the difference) unless ``env`` has these agents, spaces and shared features.

        :param env: the PettingZoo ``ParallelEnv`` the demonstrations are to be used on.
        :param include_shared: whether the learners' views include the env's shared features (then the
            demonstrations must have them, of the same size).
        """
        target = JointView.from_parallel_env(env, include_shared=include_shared)
        recorded = f" (recorded on {self.meta['env']} {self.meta.get('env_kwargs', {})})" if self.meta.get("env") else ""
        if tuple(target.agents) != tuple(self.view.agents):
            raise DemonstrationMismatch(
                f"demonstrations' agents {list(self.view.agents)} are not the env's {list(target.agents)}{recorded}")
        for agent in target.agents:
            for what, mine, theirs in (("observation", self.view.observation_spaces, target.observation_spaces),
                                       ("action", self.view.action_spaces, target.action_spaces)):
                problem = _box_difference(mine[agent], theirs[agent])
                if problem:
                    raise DemonstrationMismatch(f"demonstrations' {what} space of agent {agent!r} {problem}{recorded}")
        if target.shared_space is not None:
            if self.view.shared_space is None:
                raise DemonstrationMismatch(
                    f"the env has {target.shared_space.shape[0]} shared features, the demonstrations none{recorded}")
            problem = _box_difference(self.view.shared_space, target.shared_space)
            if problem:
                names = getattr(env, "shared_feature_names", None)
                named = f" (the env's: {', '.join(names)})" if names else ""
                raise DemonstrationMismatch(f"demonstrations' shared features {problem}{named}{recorded}")

    # -- files ---------------------------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike, overwrite: bool = False) -> Path:
        """Write a Minari dataset folder at ``path`` (atomically: a half-written dataset never has the name).

        ``overwrite`` replaces only a dataset sb3-aen wrote (anything else at ``path`` is refused).
        """
        # heavy: h5py and the Minari storage, for the commands that read or write demonstrations only
        from minari import __version__ as minari_version
        from minari.data_collector.episode_buffer import EpisodeBuffer
        from minari.dataset.minari_storage import MinariStorage

        path = Path(path).absolute()  # Minari's storage joins a relative folder onto itself
        if path.exists():
            if not overwrite:
                raise FileExistsError(f"{path} exists: choose another folder or pass overwrite=True (--overwrite)")
            if not _is_our_dataset(path):
                raise FileExistsError(f"{path} exists and is not a dataset sb3-aen wrote: not replacing it")
        if not self.episodes:
            raise ValueError("no episodes to save")
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            tmp.mkdir(parents=True)
            storage = MinariStorage.new(tmp / "data", observation_space=self._observation_space(),
                                        action_space=self._action_space(), data_format="hdf5")
            agents = self.view.agents
            storage.update_metadata({
                "dataset_id": f"sb3_aen/{_id_part(self.meta.get('env', 'team'))}/{_id_part(path.name)}-v0",
                "minari_version": minari_version,
                "author": {"sb3-aen record"},
                "algorithm_name": str(self.meta.get("producer", "unknown")),
                "description": f"{len(self.episodes)} episodes of a {len(agents)}-agent team ({', '.join(agents)}), "
                               f"recorded by sb3-aen; per-agent rewards and episode ends in infos",
                "sb3_aen": json.dumps({"format": FORMAT, "format_version": FORMAT_VERSION, **self.meta}),
            })
            storage.update_episodes([self._episode_buffer(EpisodeBuffer, k, ep) for k, ep in enumerate(self.episodes)])
            if path.exists():  # overwrite: the old dataset goes only once the new one is complete
                old = path.with_name(f".{path.name}.old-{os.getpid()}")
                os.replace(path, old)
                os.replace(tmp, path)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, path)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return path

    def _observation_space(self) -> spaces.Dict:
        parts: dict[str, spaces.Space] = dict(self.view.observation_spaces)
        if self.view.shared_space is not None:
            parts[SHARED_KEY] = self.view.shared_space
        return spaces.Dict({k: parts[k] for k in (*self.view.agents, *([SHARED_KEY] if SHARED_KEY in parts else []))})

    def _action_space(self) -> spaces.Dict:
        return spaces.Dict({a: self.view.action_spaces[a] for a in self.view.agents})

    def _episode_buffer(self, cls: Any, k: int, ep: DemoEpisode) -> Any:
        agents = self.view.agents
        obs = {a: np.asarray(ep.observations[a], dtype=np.float32) for a in agents}
        if ep.shared is not None:
            obs[SHARED_KEY] = np.asarray(ep.shared, dtype=np.float32)

        def with_reset_row(values: Mapping[str, np.ndarray], dtype: Any) -> dict[str, np.ndarray]:
            return {a: np.concatenate([np.zeros(1, dtype=dtype), np.asarray(values[a], dtype=dtype)]) for a in agents}

        team_reward = np.mean([ep.rewards[a] for a in agents], axis=0)
        terminated = np.logical_or.reduce([ep.terminations[a] for a in agents])
        truncated = ~terminated & np.logical_or.reduce([ep.truncations[a] for a in agents])
        return cls(
            id=k, seed=ep.seed, observations=obs,
            actions={a: np.asarray(ep.actions[a], dtype=np.float32) for a in agents},
            rewards=[float(r) for r in team_reward], terminations=[bool(t) for t in terminated],
            truncations=[bool(t) for t in truncated],
            infos={"reward": with_reset_row(ep.rewards, np.float32), "terminated": with_reset_row(ep.terminations, bool),
                   "truncated": with_reset_row(ep.truncations, bool)},
        )


# -- reading -------------------------------------------------------------------------------------------------------
def load_demonstrations(source: str | os.PathLike | Demonstrations, episodes: int | None = None) -> Demonstrations:
    """Read demonstrations: a folder written by ``sb3-aen record`` / :meth:`Demonstrations.save`, the ``data``
    folder of any Minari dataset, or the id of a dataset in the local Minari root (``minari list local``).

    :param source: the path or id (or already-read :class:`Demonstrations`, returned as they are).
    :param episodes: keep only the first N episodes (``None``: all).
    """
    if isinstance(source, Demonstrations):
        demos = source
    else:
        demos = _from_minari(_open_minari(source), str(source))
    return demos.head(episodes) if episodes is not None else demos


def _open_minari(source: str | os.PathLike) -> Any:
    import minari  # heavy: h5py and the Minari storage

    path = Path(source).absolute()
    for data in (path / "data", path):
        if (data / "metadata.json").is_file():
            return minari.MinariDataset(data)
    if path.exists():
        raise FileNotFoundError(f"{path} is not a Minari dataset (no data/metadata.json): record one with `sb3-aen record`")
    try:
        return minari.load_dataset(str(source))
    except Exception as exc:  # Minari raises several kinds for an unknown id
        raise FileNotFoundError(
            f"no demonstrations at {source!r}: give a folder written by `sb3-aen record` or a local Minari dataset id "
            f"({type(exc).__name__}: {exc})") from None


def _from_minari(dataset: Any, source: str) -> Demonstrations:
    obs_space, act_space = dataset.observation_space, dataset.action_space
    if not isinstance(obs_space, spaces.Dict) or not isinstance(act_space, spaces.Dict):
        raise DemonstrationMismatch(
            f"{source}: not a team dataset: its observation and action spaces must be Dicts with one Box per agent "
            f"(observation {type(obs_space).__name__}, action {type(act_space).__name__})")
    agents = tuple(act_space.spaces)
    extra = [k for k in obs_space.spaces if k not in agents and k != SHARED_KEY]
    missing = [a for a in agents if a not in obs_space.spaces]
    if extra or missing:
        raise DemonstrationMismatch(
            f"{source}: observation entries {list(obs_space.spaces)} do not match the agents {list(agents)} "
            f"(+ optional {SHARED_KEY!r}): missing {missing}, unknown {extra}")
    # a Box per agent (and for the shared features), as `sb3-aen record` writes them
    view = JointView(agents, {a: cast(spaces.Box, obs_space[a]) for a in agents},
                     {a: cast(spaces.Box, act_space[a]) for a in agents},
                     cast("spaces.Box | None", obs_space.spaces.get(SHARED_KEY)))
    meta = json.loads(dataset.storage.metadata.get("sb3_aen", "{}") or "{}")
    if meta.get("format", FORMAT) != FORMAT or int(meta.get("format_version", FORMAT_VERSION)) > FORMAT_VERSION:
        raise DemonstrationMismatch(f"{source}: format {meta.get('format')} v{meta.get('format_version')} is newer "
                                    f"than this sb3-aen reads ({FORMAT} v{FORMAT_VERSION}): upgrade sb3-aen")
    # the reset seeds are episode metadata in Minari, not episode data
    seeds = {int(m["id"]): m.get("seed") for m in dataset.storage.get_episode_metadata(dataset.episode_indices)}
    episodes = []
    for ep in dataset.iterate_episodes():
        infos = ep.infos or {}

        def per_agent(key: str, fallback: np.ndarray, dtype: Any, infos: Mapping[str, Any] = infos) -> dict[str, np.ndarray]:
            values = infos.get(key)
            if isinstance(values, Mapping) and all(a in values for a in agents):
                return {a: np.asarray(values[a], dtype=dtype)[1:] for a in agents}  # row 0: the reset
            return {a: np.asarray(fallback, dtype=dtype) for a in agents}  # a dataset of a shared reward / end

        episodes.append(DemoEpisode(
            observations={a: np.asarray(ep.observations[a], dtype=np.float32) for a in agents},
            shared=np.asarray(ep.observations[SHARED_KEY], dtype=np.float32) if view.shared_space is not None else None,
            actions={a: np.asarray(ep.actions[a], dtype=np.float32) for a in agents},
            rewards=per_agent("reward", ep.rewards, np.float32),
            terminations=per_agent("terminated", ep.terminations, bool),
            truncations=per_agent("truncated", ep.truncations, bool),
            seed=seeds.get(ep.id),
        ))
    return Demonstrations(view, episodes, meta={k: v for k, v in meta.items() if k not in ("format", "format_version")})


def _is_our_dataset(path: Path) -> bool:
    try:
        metadata = json.loads((path / "data" / "metadata.json").read_text())
        return json.loads(metadata.get("sb3_aen", "{}")).get("format") == FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def _id_part(text: str) -> str:
    """A Minari dataset-id component: no slashes or dashes (Minari parses those)."""
    return "".join(c if c.isalnum() or c == "_" else "_" for c in str(text)) or "team"


def _box_difference(recorded: spaces.Box, target: spaces.Box) -> str:
    if recorded.shape != target.shape:
        return f"has shape {recorded.shape}, the env's {target.shape}"
    if not (np.array_equal(recorded.low, target.low) and np.array_equal(recorded.high, target.high)):
        return (f"has bounds [{np.min(recorded.low):g}, {np.max(recorded.high):g}], the env's "
                f"[{np.min(target.low):g}, {np.max(target.high):g}] (actions are rescaled by them)")
    return ""


# -- producing -----------------------------------------------------------------------------------------------------
class _EpisodeWriter:
    """Collects one episode step by step (shared by the recorder function and the team callback)."""

    def __init__(self, view: JointView) -> None:
        self.view = view
        self.episodes: list[DemoEpisode] = []
        self._rows: dict[str, list[Any]] | None = None
        self._seed: int | None = None

    def begin(self, obs: Mapping[str, Any], shared: Any, seed: int | None = None) -> None:
        agents = self.view.agents
        self._rows = {"shared": [shared], **{f"obs/{a}": [np.asarray(obs[a], dtype=np.float32)] for a in agents}}
        for key in ("act", "rew", "term", "trunc"):
            self._rows.update({f"{key}/{a}": [] for a in agents})
        self._seed = seed

    def step(self, actions: Mapping[str, Any], obs: Mapping[str, Any], shared: Any, rewards: Mapping[str, Any],
             terms: Mapping[str, Any], truncs: Mapping[str, Any]) -> None:
        assert self._rows is not None, "begin() first"
        rows = self._rows
        rows["shared"].append(shared)
        for a in self.view.agents:
            rows[f"obs/{a}"].append(np.asarray(obs[a], dtype=np.float32))
            rows[f"act/{a}"].append(np.asarray(actions[a], dtype=np.float32).reshape(-1))
            rows[f"rew/{a}"].append(float(rewards.get(a, 0.0)))
            rows[f"term/{a}"].append(bool(terms.get(a, False)))
            rows[f"trunc/{a}"].append(bool(truncs.get(a, False)))

    def cut(self) -> None:
        """Mark the last recorded step as the episode's (cut-off) end."""
        if self._rows is not None:
            for a in self.view.agents:
                if self._rows[f"trunc/{a}"]:
                    self._rows[f"trunc/{a}"][-1] = True

    def end(self) -> None:
        """Close the episode (kept if it has at least one step)."""
        rows, self._rows = self._rows, None
        if not rows or not rows[f"act/{self.view.agents[0]}"]:
            return
        agents = self.view.agents
        self.episodes.append(DemoEpisode(
            observations={a: np.stack(rows[f"obs/{a}"]) for a in agents},
            shared=None if self.view.shared_space is None else np.stack(rows["shared"]).astype(np.float32),
            actions={a: np.stack(rows[f"act/{a}"]) for a in agents},
            rewards={a: np.asarray(rows[f"rew/{a}"], dtype=np.float32) for a in agents},
            terminations={a: np.asarray(rows[f"term/{a}"], dtype=bool) for a in agents},
            truncations={a: np.asarray(rows[f"trunc/{a}"], dtype=bool) for a in agents},
            seed=self._seed,
        ))


def _shared(env: Any, view: JointView) -> np.ndarray | None:
    return None if view.shared_space is None else np.asarray(env.shared_observation(), dtype=np.float32)


def record_demonstrations(
    env: Any,
    policy: Callable[[Mapping[str, np.ndarray]], Mapping[str, Any]] | Any,
    n_episodes: int,
    seed: int | None = None,
    noise_std: float | None = None,
    max_steps: int | None = None,
    meta: Mapping[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Demonstrations:
    """Run ``policy`` on ``env`` for ``n_episodes`` episodes and return what it did.

    :param env: a PettingZoo ``ParallelEnv`` (flat Box spaces; shared features are recorded if it has any).
    :param policy: ``{agent: obs} -> {agent: action}`` (e.g. :class:`~sb3_aen.envs.two_arm_lift.ScriptedLift`,
        a teleop function), or an object with such a ``predict`` (a :class:`~sb3_aen.multiagent.Coordinator`:
        its deterministic actions). If it has ``reset()``, that is called at every episode's start.
    :param n_episodes: how many episodes.
    :param seed: the first reset's seed (later resets continue the env's stream, like training).
    :param noise_std: add N(0, std) in the rescaled [-1, 1] action units (then clip), like the warm-up's
        ``warmup_action_std``: demonstrations that show the neighbourhood of the demonstrated actions.
    :param max_steps: end an episode after this many steps as truncated (``None``: the env's own limit).
    :param meta: what to store about the source (``env``, ``env_kwargs``, ``producer``...).
    :param progress: called with (episodes done, n_episodes) after each episode.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    if noise_std is not None and not noise_std > 0:
        raise ValueError(f"noise_std must be > 0 (or None), got {noise_std}")
    view = JointView.from_parallel_env(env)
    act = _as_joint_policy(policy, view)
    rng = np.random.default_rng(seed)
    writer = _EpisodeWriter(view)
    obs, _ = env.reset(seed=seed)
    for k in range(n_episodes):
        if hasattr(policy, "reset"):
            policy.reset()
        writer.begin(obs, _shared(env, view), seed=seed if k == 0 else None)
        steps = 0
        while True:
            actions = _checked_actions(act(obs), view)
            if noise_std is not None:
                actions = {a: _noisy(actions[a], view.action_spaces[a], noise_std, rng) for a in view.agents}
            new_obs, rewards, terms, truncs, infos = env.step(actions)
            steps += 1
            if any(info.get("sim_unstable") for info in infos.values()):
                # a diverged simulation step is no transition of the task (the learners drop it too): the
                # episode ends before it, cut off rather than terminal
                writer.cut()
                break
            cut = max_steps is not None and steps >= max_steps
            truncs = {a: bool(truncs.get(a, False)) or cut for a in view.agents}
            writer.step(actions, new_obs, _shared(env, view), rewards, terms, truncs)
            obs = new_obs
            if any(terms.get(a, False) or truncs[a] for a in view.agents):
                break
        writer.end()
        obs, _ = env.reset()
        if progress is not None:
            progress(k + 1, n_episodes)
    return Demonstrations(view, writer.episodes, meta=dict(meta or {}))


def _as_joint_policy(policy: Any, view: JointView) -> Callable[[Mapping[str, np.ndarray]], Mapping[str, Any]]:
    if hasattr(policy, "predict") and hasattr(policy, "models"):  # a Coordinator: its deterministic actions
        return lambda obs: policy.predict(obs, deterministic=True)
    if callable(policy):
        return policy
    raise TypeError(f"policy must be a callable {{agent: obs}} -> {{agent: action}} or a team, got {type(policy).__name__}")


def _checked_actions(actions: Any, view: JointView) -> dict[str, np.ndarray]:
    if not isinstance(actions, Mapping):
        raise TypeError(f"the policy returned {type(actions).__name__}; expected {{agent: action}} for {list(view.agents)}")
    missing = [a for a in view.agents if a not in actions]
    if missing:
        raise ValueError(f"the policy returned no action for agents {missing}")
    out = {}
    for a in view.agents:
        x = np.asarray(actions[a], dtype=np.float32).reshape(-1)
        if x.shape != view.action_spaces[a].shape:
            raise ValueError(f"the policy's action for {a!r} has shape {x.shape}; the env's is {view.action_spaces[a].shape}")
        out[a] = x
    return out


def _noisy(action: np.ndarray, box: spaces.Box, std: float, rng: np.random.Generator) -> np.ndarray:
    low, high = box.low.astype(np.float32), box.high.astype(np.float32)
    scaled = 2.0 * (action - low) / (high - low) - 1.0
    scaled = np.clip(scaled + rng.normal(0.0, std, size=scaled.shape), -1.0, 1.0)
    return (low + 0.5 * (scaled + 1.0) * (high - low)).astype(np.float32)


class DemonstrationRecorder(BaseCallback):
    """A team callback (``Coordinator.learn(callback=...)``) that records the team's own episodes.

    ``recorder.demonstrations`` after ``learn()``: every joint step the team took, in the dataset format (an
    episode still open when ``learn()`` returns is kept, unfinished). With ``warmup_only=True`` it records
    only while every model is still before its ``learning_starts``: the warm-up, e.g. the scripted lift.
    """

    def __init__(self, warmup_only: bool = False, meta: Mapping[str, Any] | None = None) -> None:
        super().__init__()
        self.warmup_only = warmup_only
        self.meta = dict(meta or {})
        self._writer: _EpisodeWriter | None = None

    def _on_training_start(self) -> None:
        team = cast("Coordinator", self.model)  # a team callback: its model is the Coordinator
        self._view = JointView.from_parallel_env(team.env, include_shared=team.include_shared)
        self._writer = _EpisodeWriter(self._view)

    def _on_step(self) -> bool:
        team, loc, writer = cast("Coordinator", self.model), self.locals, self._writer
        assert writer is not None
        if self.warmup_only and team.num_timesteps > min(m.learning_starts for m in team.models.values()):
            return True
        if writer._rows is None:
            writer.begin(loc["joint_obs"], loc["shared"])
        infos = loc.get("infos") or {}
        if any(info.get("sim_unstable") for info in infos.values()):
            writer.cut()  # the learners drop this step; the team resets
            writer.end()
            return True
        writer.step(loc["joint_actions"], loc["new_joint_obs"], loc["new_shared"], loc["rewards"],
                    loc["terminations"], loc["truncations"])
        if loc["done"]:
            writer.end()
        return True

    def _on_training_end(self) -> None:
        if self._writer is not None and self._writer._rows is not None:
            self._writer.end()

    @property
    def demonstrations(self) -> Demonstrations:
        if self._writer is None:
            raise RuntimeError("DemonstrationRecorder has recorded nothing: pass it to Coordinator.learn(callback=...)")
        return Demonstrations(self._view, list(self._writer.episodes), meta=self.meta)


# -- using -----------------------------------------------------------------------------------------------------------
def add_to_team(team: Any, demonstrations: str | os.PathLike | Demonstrations) -> int:
    """Pre-fill every learner's replay buffer of ``team`` (a Coordinator) with the demonstrations.

    Each agent's rows are what the Coordinator would have stored had the team acted so: x_t and x_{t+1} on the
    agent's view (the final observation at an episode end), the action in SB3's rescaled units (clipped to
    [-1, 1]), the agent's reward, the team's episode end with ``TimeLimit.truncated`` unless the agent
    terminated, and for an AEN learner the a^o its AEN estimates now (before training: the estimate the warm-up
    stores too). Nothing else changes: ``num_timesteps`` stays, so ``learning_starts`` counts env steps.

    :return: the transitions added per agent.
    """
    demos = load_demonstrations(demonstrations)
    demos.check_env(team.env, include_shared=team.include_shared)
    for agent in team.agents:
        spec = team.specs[agent]
        order = (agent, *spec.partners)
        _add_rows(team.models[agent], agent, demos,
                  lambda obs, shared, order=order, spec=spec: spec.observation({a: obs[a] for a in order}, shared),
                  lambda actions, agent=agent: actions[agent],
                  lambda ep, agent=agent: (ep.rewards[agent], ep.terminations[agent]))
    return demos.n_transitions


def add_to_model(model: Any, env: Any, demonstrations: str | os.PathLike | Demonstrations,
                 include_shared: bool = True) -> int:
    """Pre-fill a centralized learner's replay buffer (one SB3 model on :class:`~sb3_aen.multiagent.views.CentralizedEnv`
    of ``env``): joint observation, joint action, the agents' mean reward, terminal if any agent terminated.

    :return: the transitions added.
    """
    demos = load_demonstrations(demonstrations)
    demos.check_env(env, include_shared=include_shared)
    view = JointView.from_parallel_env(env, include_shared=include_shared)
    agents = view.agents

    def rewards_and_ends(ep: DemoEpisode) -> tuple[np.ndarray, np.ndarray]:
        return (np.mean([ep.rewards[a] for a in agents], axis=0),
                np.logical_or.reduce([ep.terminations[a] for a in agents]))

    _add_rows(model, "centralized", demos, lambda obs, shared: view.join_observation(obs, shared),
              lambda actions: np.concatenate([actions[a] for a in agents], axis=-1), rewards_and_ends)
    return demos.n_transitions


def _add_rows(model: Any, who: str, demos: Demonstrations, observe: Callable[..., np.ndarray],
              act: Callable[..., np.ndarray],  # (actions: Mapping[str, np.ndarray], ...)
              reward_and_terminal: Callable[..., tuple[np.ndarray, np.ndarray]]) -> None:  # (episode: DemoEpisode, ...)
    buffer = getattr(model, "replay_buffer", None)
    if buffer is None:
        raise TypeError(f"{who}: {type(model).__name__} has no replay buffer to pre-fill (an off-policy SB3 model has)")
    free = buffer.buffer_size - (buffer.buffer_size if buffer.full else buffer.pos)
    if demos.n_transitions > free:
        raise ValueError(f"{who}: {demos.n_transitions} demonstration transitions do not fit the replay buffer "
                         f"({free} of {buffer.buffer_size} rows free): raise buffer_size or use fewer episodes")
    aen = getattr(model, "aen", None)
    for ep in demos.episodes:
        x = observe(ep.observations, ep.shared)  # (T+1, dim)
        scaled = np.clip(model.policy.scale_action(act(ep.actions)), -1.0, 1.0).astype(np.float32)
        rewards, terminal = reward_and_terminal(ep)
        done = ep.done.copy()
        partner = None
        if isinstance(buffer, AENReplayBuffer):
            partner = (model._estimate_scaled(x[:-1]) if aen is not None
                       else np.zeros((len(ep), buffer.partner_action_dim), dtype=np.float32))
        for t in range(len(ep)):
            info = {"TimeLimit.truncated": bool(done[t] and not terminal[t])}
            extra = {} if partner is None else {"partner_actions": partner[t : t + 1]}
            buffer.add(x[t : t + 1], x[t + 1 : t + 2], scaled[t : t + 1], np.array([rewards[t]], dtype=np.float32),
                       np.array([done[t]]), [info], **extra)


def describe(demos: Demonstrations) -> str:
    """One line for logs: episodes, transitions, mean return, producer."""
    return (f"{len(demos.episodes)} episodes, {demos.n_transitions} transitions per agent, mean return "
            f"{demos.mean_return:.2f}, from {demos.meta.get('producer', 'an unknown producer')}")

