"""Hyperparameters in rl-zoo3's YAML format, read the way rl-zoo3 reads them.

``zoo_hyperparams/<algo>.yml`` is keyed by env id (``sb3_aen/TwoArmLift-v0``, ...). The loader interprets
rl-zoo3's own keys and passes everything else to the model constructor:

- ``n_timesteps``: default training budget;
- ``policy``: the policy (alias such as ``"MlpPolicy"`` or a dotted class name);
- ``noise_type`` / ``noise_std``: ``normal`` -> ``NormalActionNoise``, ``ornstein-uhlenbeck`` ->
  ``OrnsteinUhlenbeckActionNoise``, with sigma ``noise_std`` in SB3's rescaled [-1, 1] action units
  (built per model, once its action size is known);
- ``policy_kwargs`` / ``replay_buffer_kwargs``: a string is ``eval()``-ed (``dict``, ``nn``/``th`` available),
  as rl-zoo3 does;
- ``env_kwargs``: keyword arguments of the env factory;
- ``n_envs``: parallel environments (the centralized ``td3`` only);
- ``train_freq`` given as a list becomes a tuple; ``lin_<x>`` strings are linear schedules;
- ``normalize``, ``frame_stack``, ``env_wrapper``, ``vec_env_wrapper``, ``callback``: not supported here
  (use ``python -m sb3_aen.zoo train``), refused with a clear error.

``--set key=value`` overrides (value parsed as YAML; ``env_kwargs.delta=0.015`` reaches into a dict)
are applied to the raw hyperparameters before interpretation, so the resolved config written into a
run folder is plain data that reproduces the run.
"""

from __future__ import annotations

import copy
import inspect
import math
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sb3_aen import presets, registry

# Algorithm names of the command line -> how they are trained, read from sb3_aen.registry.
#   team: one model per arm through make_team (the Coordinator); single: one SB3 model on the joint view.
ALGOS: dict[str, dict[str, Any]] = {
    spec.name: {"kind": spec.kind, "team_algo": spec.team_name, "label": spec.label, "preset": spec.preset}
    for spec in registry.REGISTRY
}
# Short env names of the command line -> hyperparameter key (the gymnasium id where there is one).
ENVS: dict[str, str] = {
    "two_arm_lift": "sb3_aen/TwoArmLift-v0",
    "cooperative": "sb3_aen/CooperativeLift-v0",
}
BACKENDS: tuple[str, ...] = ("mujoco", "robosuite")

# Keys rl-zoo3 understands that sb3-aen's workflows do not implement.
_UNSUPPORTED = {
    "normalize": "observation/reward normalization (VecNormalize)",
    "frame_stack": "frame stacking",
    "env_wrapper": "env wrappers",
    "vec_env_wrapper": "VecEnv wrappers",
    "callback": "callbacks from the hyperparameter file",
    "monitor_kwargs": "Monitor arguments",
}
# rl-zoo3 keys the loader consumes (everything else goes to the model constructor).
_ZOO_KEYS = {"n_timesteps", "policy", "noise_type", "noise_std", "env_kwargs", "n_envs", "warmup_policy", "demos",
             "demo_episodes"}
# Warm-up behaviour policies the workflows can build on the env (`warmup_policy: scripted`; none by default).
WARMUP_POLICIES = ("scripted",)


_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


class ConfigError(ValueError):
    """A hyperparameter file, override or argument is unusable (printed as one line by the CLI)."""


def hyperparams_dir() -> Path:
    """The folder of the shipped presets, ``sb3_aen/presets/`` (package data; ``zoo_hyperparams/`` in a checkout)."""
    return presets.directory()


def check_algo(algo: str) -> str:
    """Return the canonical algorithm name or raise :class:`ConfigError` naming the known ones."""
    key = str(algo).lower().replace("-", "_")
    if key not in ALGOS:
        raise ConfigError(f"unknown algorithm {algo!r}; choose one of {', '.join(ALGOS)}")
    return key


def check_env(env: str) -> str:
    """Return the canonical env name (``two_arm_lift`` / ``cooperative``); accepts the env ids too."""
    if env in ENVS:
        return env
    for name, env_id in ENVS.items():
        if env == env_id:
            return name
    raise ConfigError(f"unknown env {env!r}; choose one of {', '.join(ENVS)} (or their ids {', '.join(ENVS.values())})")


def check_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    return backend


# numpy seeds are 32-bit; each arm of a team and each parallel env adds its index to the run's seed
MAX_SEED = 2**31 - 1
# `seeds --seeds` runs at most this many (a range is counted before it is listed)
MAX_SEEDS = 10_000


def check_seed(seed: Any, flag: str = "--seed") -> int:
    """A seed: a whole number in 0..MAX_SEED (2**70 used to be refused by numpy only once training started)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"{flag}: a seed is a whole number from 0 to {MAX_SEED} (2**31 - 1), got {seed!r}")
    return int(seed)


def check_delta(delta: Any) -> float:
    """A safety limit in metres: a finite number > 0 (the task's own rule, reported as a ConfigError)."""
    from sb3_aen.envs.two_arm_lift.task import validate_delta  # heavy: MuJoCo (the lift package); keeps --help fast

    try:
        return validate_delta(delta)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


# -- overrides ------------------------------------------------------------------------------------------
def parse_overrides(items: Iterable[str] | None) -> dict[str, Any]:
    """``["learning_rate=3e-4", "env_kwargs.delta=0.015"]`` -> ``{"learning_rate": 0.0003, "env_kwargs.delta": 0.015}``.

    Values are parsed as YAML (numbers, booleans, lists, ``null``); anything else stays a string.
    """
    import yaml  # ~0.1 s: kept off `sb3-aen --help`, which imports this module

    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, raw = str(item).partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--set takes key=value, got {item!r}")
        try:
            value = yaml.safe_load(raw) if raw.strip() else ""
        except yaml.YAMLError:
            value = raw
        # YAML 1.1 reads 1e-3 as a string (it wants 1.0e-3); users write 1e-3.
        if isinstance(value, str) and _FLOAT.fullmatch(value.strip()):
            value = float(value)
        out[key] = value
    return out


def apply_overrides(hyperparams: Mapping[str, Any], overrides: Mapping[str, Any] | None) -> dict[str, Any]:
    """A copy of ``hyperparams`` with ``overrides`` applied (dotted keys reach into nested dicts)."""
    hp = copy.deepcopy(dict(hyperparams))
    for key, value in (overrides or {}).items():
        parts = key.split(".")
        node = hp
        for part in parts[:-1]:
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                raise ConfigError(f"--set {key}: {part!r} is {child!r}, not a mapping")
            node = child
        node[parts[-1]] = value
    return hp


# -- reading --------------------------------------------------------------------------------------------
def read_hyperparams_file(path: str | Path, env_id: str) -> dict[str, Any]:
    """The raw entry for ``env_id`` of an rl-zoo3 hyperparameter file."""
    try:
        import yaml  # ~0.1 s: kept off `sb3-aen --help`, which imports this module
    except ImportError:  # pragma: no cover - PyYAML comes with rl_zoo3 and matplotlib's stack
        raise ConfigError("reading hyperparameter files needs PyYAML: pip install pyyaml") from None
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"hyperparameter file {path} not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of env ids to hyperparameters")
    if env_id not in data:
        raise ConfigError(f"{path} has no entry for {env_id!r} (it has {', '.join(map(str, data)) or 'none'})")
    entry = data[env_id]
    if not isinstance(entry, dict):
        raise ConfigError(f"{path}: the entry for {env_id!r} is not a mapping")
    return entry


class LinearSchedule:
    """rl-zoo3's ``lin_<x>``: ``progress_remaining * initial_value`` (a class so that it pickles into zips)."""

    def __init__(self, initial_value: float) -> None:
        self.initial_value = float(initial_value)

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.initial_value

    def __repr__(self) -> str:
        return f"lin_{self.initial_value:g}"


def _eval_kwargs(text: str, key: str) -> Any:
    # heavy: torch, only for a policy_kwargs string; keeps `sb3-aen --help` fast
    import torch as th
    from torch import nn

    try:
        return eval(text, {"dict": dict, "list": list, "tuple": tuple, "nn": nn, "th": th, "torch": th})
    except Exception as exc:
        raise ConfigError(f"{key}: cannot evaluate {text!r} ({type(exc).__name__}: {exc})") from None


@dataclass
class ResolvedConfig:
    """Hyperparameters of one run, interpreted.

    :param algo: a name of :mod:`sb3_aen.registry` (``aen_td3``, ``itd3``, ``aen_sac``, ``td3``).
    :param env_id: the hyperparameter key (``sb3_aen/TwoArmLift-v0``, ...).
    :param hyperparams: the raw entry after overrides (plain data: what ``config.json``/``config.yml`` store).
    :param source: the file it came from (``None``: given as a dict).
    """

    algo: str
    env_id: str
    hyperparams: dict[str, Any]
    source: str | None = None
    timesteps: int | None = None
    policy: Any = "MlpPolicy"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    model_kwargs: dict[str, Any] = field(default_factory=dict)
    noise_type: str | None = None
    noise_std: float = 0.0
    n_envs: int = 1
    warmup_policy: str | None = None
    # recorded episodes that pre-fill the replay buffers (sb3_aen.multiagent.demonstrations): a dataset folder or a
    # Minari id, and how many of its episodes (None: all)
    demos: str | None = None
    demo_episodes: int | None = None

    def make_action_noise(self, n_actions: int) -> Any:
        """A fresh action-noise object for a model with ``n_actions`` actions (``None`` without noise)."""
        if not self.noise_type or self.noise_std <= 0:
            return None
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise  # heavy: SB3

        mean, sigma = np.zeros(n_actions), self.noise_std * np.ones(n_actions)
        if self.noise_type == "normal":
            return NormalActionNoise(mean=mean, sigma=sigma)
        return OrnsteinUhlenbeckActionNoise(mean=mean, sigma=sigma)


def resolve_hyperparams(algo: str, env_id: str, hyperparams: Mapping[str, Any], source: str | None = None) -> ResolvedConfig:  # noqa: C901 - one independent check per rl-zoo3 key, top to bottom
    """Interpret one raw rl-zoo3 entry (see the module docstring)."""
    algo = check_algo(algo)
    hp = copy.deepcopy(dict(hyperparams))
    for key, what in _UNSUPPORTED.items():
        if key in hp and hp[key] not in (None, False, {}, ""):
            raise ConfigError(
                f"hyperparameter {key!r} ({what}) is not supported by sb3-aen train; "
                "remove it or use `python -m sb3_aen.zoo train`"
            )
    cfg = ResolvedConfig(algo=algo, env_id=env_id, hyperparams=copy.deepcopy(hp), source=source)
    if "n_timesteps" in hp:
        try:
            cfg.timesteps = int(float(hp["n_timesteps"]))
        except (TypeError, ValueError):
            raise ConfigError(f"n_timesteps must be a number, got {hp['n_timesteps']!r}") from None
    cfg.policy = hp.get("policy", "MlpPolicy")
    env_kwargs = hp.get("env_kwargs") or {}
    if isinstance(env_kwargs, str):
        env_kwargs = _eval_kwargs(env_kwargs, "env_kwargs")
    if not isinstance(env_kwargs, dict):
        raise ConfigError(f"env_kwargs must be a mapping, got {env_kwargs!r}")
    cfg.env_kwargs = dict(env_kwargs)
    noise_type = hp.get("noise_type")
    if noise_type not in (None, "normal", "ornstein-uhlenbeck"):
        raise ConfigError(f"noise_type must be 'normal' or 'ornstein-uhlenbeck', got {noise_type!r}")
    cfg.noise_type = noise_type
    noise_std = hp.get("noise_std", 0.0) or 0.0
    if isinstance(noise_std, str):
        try:
            noise_std = float(noise_std)
        except ValueError:
            raise ConfigError(f"noise_std must be a number, got {noise_std!r}") from None
    cfg.noise_std = check_finite_number("noise_std", noise_std, lambda x: x >= 0, ">= 0")
    warmup = hp.get("warmup_policy")
    if warmup not in (None, "", "none", *WARMUP_POLICIES):
        raise ConfigError(f"warmup_policy must be one of {', '.join(WARMUP_POLICIES)} (or none), got {warmup!r}")
    cfg.warmup_policy = warmup if warmup in WARMUP_POLICIES else None
    demos = hp.get("demos")
    cfg.demos = None if demos in (None, "", "none") else str(demos)
    if hp.get("demo_episodes") not in (None, "", "none"):
        try:
            cfg.demo_episodes = int(hp["demo_episodes"])
        except (TypeError, ValueError):
            raise ConfigError(f"demo_episodes must be an integer, got {hp['demo_episodes']!r}") from None
        if cfg.demo_episodes < 1 or not cfg.demos:
            raise ConfigError(f"demo_episodes={hp['demo_episodes']} needs demos= and must be >= 1")
    try:
        cfg.n_envs = int(hp.get("n_envs", 1))
    except (TypeError, ValueError):
        raise ConfigError(f"n_envs must be an integer, got {hp.get('n_envs')!r}") from None

    kwargs = {k: v for k, v in hp.items() if k not in _ZOO_KEYS and k not in _UNSUPPORTED}
    # rl-zoo3 writes these as Python expressions ("dict(net_arch=[64, 64])"); so may a --set override
    for key in ("policy_kwargs", "replay_buffer_kwargs", "partner_action_observation"):
        if isinstance(kwargs.get(key), str):
            kwargs[key] = _eval_kwargs(kwargs[key], key)
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    for key, value in list(kwargs.items()):
        if isinstance(value, str) and value.startswith("lin_"):
            try:
                kwargs[key] = LinearSchedule(float(value[4:]))
            except ValueError:
                raise ConfigError(f"{key}: bad linear schedule {value!r} (expected lin_<number>)") from None
        elif key in ("learning_rate", "tau", "gamma", "target_policy_noise", "target_noise_clip") and isinstance(value, str):
            try:
                kwargs[key] = float(value)
            except ValueError:
                raise ConfigError(f"{key} must be a number, got {value!r}") from None
    for key in ("buffer_size", "batch_size", "learning_starts", "gradient_steps", "policy_delay"):
        if key in kwargs and isinstance(kwargs[key], (float, str)):
            try:
                number = float(kwargs[key])
            except ValueError:
                raise ConfigError(f"{key} must be an integer, got {kwargs[key]!r}") from None
            # 1e6 is a whole number; 1.5 is left as it is for check_hyperparameter_ranges to refuse (not floored)
            kwargs[key] = int(number) if number.is_integer() else number
    _check_constructor_kwargs(algo, kwargs)
    check_hyperparameter_ranges(kwargs)
    check_policy_kwargs(kwargs.get("policy_kwargs"))
    if "replay_buffer_kwargs" in kwargs and not isinstance(kwargs["replay_buffer_kwargs"], (dict, type(None))):
        raise ConfigError(f"replay_buffer_kwargs must be a dict, got {kwargs['replay_buffer_kwargs']!r}")
    if kwargs.get("compile_update") is True:
        check_compile_update_possible()
    cfg.model_kwargs = kwargs
    return cfg


# -- ranges ---------------------------------------------------------------------------------------------
# The constructor arguments whose nonsense values SB3 accepts and trains on (batch_size=0 samples nothing,
# gamma=2 diverges, tau=nan poisons the targets): (smallest whole number) for counts, (test, range) for numbers.
_COUNTS: dict[str, int] = {"batch_size": 1, "buffer_size": 1, "learning_starts": 0, "policy_delay": 1,
                           "target_update_interval": 1, "n_critics": 1, "n_quantiles": 1,
                           "top_quantiles_to_drop_per_net": 0}
_NUMBERS: dict[str, tuple[Any, str]] = {
    "gamma": (lambda x: 0 <= x <= 1, "in [0, 1]"),
    "tau": (lambda x: 0 < x <= 1, "in (0, 1]"),
    "learning_rate": (lambda x: x > 0, "> 0"),
    "target_policy_noise": (lambda x: x >= 0, ">= 0"),
    "target_noise_clip": (lambda x: x >= 0, ">= 0"),
    "warmup_action_std": (lambda x: x >= 0, ">= 0"),
    "actor_init_scale": (lambda x: x > 0, "> 0"),
    "actor_bc_weight": (lambda x: x >= 0, ">= 0"),
    "actor_average_rate": (lambda x: 0 < x <= 1, "in (0, 1]"),
}


# options whose None means "off" (PyTorch's default initialisation, no warm-up noise, no behaviour cloning)
_NONE_IS_OFF = {"warmup_action_std", "actor_init_scale", "actor_bc_weight", "actor_average_rate"}


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def check_whole_number(key: str, value: Any, low: int) -> int:
    """``value`` as a whole number >= ``low`` (``1e6`` is one; ``1.5``, ``true``, ``nan`` are not), or ConfigError."""
    if not _is_number(value) or not math.isfinite(value) or int(value) != value or value < low:
        raise ConfigError(f"{key} must be a whole number >= {low}, got {value!r}")
    return int(value)


def check_finite_number(key: str, value: Any, test: Any = None, what: str = "") -> float:
    """``value`` as a finite number passing ``test`` (described by ``what``), or ConfigError naming ``key``."""
    if not _is_number(value) or not math.isfinite(value) or (test is not None and not test(value)):
        raise ConfigError(f"{key} must be a finite number{' ' + what if what else ''}, got {value!r}")
    return float(value)


def _check_train_freq(value: Any) -> None:
    if isinstance(value, (tuple, list)):
        if len(value) != 2 or value[1] not in ("step", "episode"):
            raise ConfigError(f"train_freq must be a whole number >= 1 or [n, 'step' | 'episode'], got {list(value)!r}")
        check_whole_number("train_freq", value[0], 1)
    else:
        check_whole_number("train_freq", value, 1)


def _check_gradient_steps(value: Any) -> None:
    # -1: as many gradient steps as env steps were collected (SB3's convention); 0 would never train
    if not (_is_number(value) and value == -1):
        try:
            check_whole_number("gradient_steps", value, 1)
        except ConfigError:
            raise ConfigError(f"gradient_steps must be a whole number >= 1 (or -1: one per env step), got {value!r}") from None


def check_hyperparameter_ranges(kwargs: Mapping[str, Any]) -> None:
    """Refuse, naming the option and its range, the constructor arguments SB3 would train on silently wrong, and
    every non-finite number among them (``tau=.nan`` used to surface mid-training as a NaN action)."""
    for key, value in kwargs.items():
        if value is None and key in _NONE_IS_OFF:
            continue
        if key in _COUNTS:
            check_whole_number(key, value, _COUNTS[key])
        elif key in _NUMBERS:
            test, what = _NUMBERS[key]
            if isinstance(value, LinearSchedule):
                check_finite_number(key, value.initial_value, test, what)
            elif not callable(value):  # a schedule given as a function is the caller's own
                check_finite_number(key, value, test, what)
        elif key == "train_freq":
            _check_train_freq(value)
        elif key == "gradient_steps":
            _check_gradient_steps(value)
        elif _is_number(value) and not math.isfinite(value):
            raise ConfigError(f"{key} must be a finite number, got {value!r}")


def _check_layer_sizes(sizes: Any, where: str) -> None:
    if not isinstance(sizes, (list, tuple)):
        raise ConfigError(f"{where} must be a list of layer sizes, got {sizes!r}")
    for size in sizes:
        if not _is_number(size) or int(size) != size or size < 1:
            raise ConfigError(f"{where}: layer sizes must be whole numbers >= 1, got {list(sizes)!r}")


def check_policy_kwargs(policy_kwargs: Any) -> None:
    """``policy_kwargs`` (after ``eval``) must be a dict, its ``net_arch`` positive layer sizes (a list, or a dict of
    lists per network): ``[-5]`` used to fail inside torch as "negative dimension", a string as AttributeError."""
    if policy_kwargs is None:
        return
    if not isinstance(policy_kwargs, dict):
        raise ConfigError(f"policy_kwargs must be a dict (e.g. dict(net_arch=[64, 64])), got {policy_kwargs!r}")
    net_arch = policy_kwargs.get("net_arch")
    if net_arch is None:
        return
    if isinstance(net_arch, dict):
        for name, sizes in net_arch.items():
            _check_layer_sizes(sizes, f"policy_kwargs net_arch[{name!r}]")
    else:
        _check_layer_sizes(net_arch, "policy_kwargs net_arch")


def check_compile_update_possible() -> None:
    """``compile_update=true`` needs what torch.compile builds CPU kernels with (a C++ compiler, a usable
    ``TORCHINDUCTOR_CACHE_DIR``); checked here so the refusal is one line before anything is built."""
    from sb3_aen.common.compiled_update import compiler_problem  # heavy: torch; only with compile_update

    problem = compiler_problem()
    if problem is not None:
        raise ConfigError(f"compile_update=true: {problem}; set compile_update=false to train eagerly")


def model_class(algo: str) -> type:
    """The SB3 class ``algo`` trains (its registry entry's: ``AENTD3`` for aen_td3 and itd3, ``AENSAC``, our ``TD3``)."""
    return registry.get(check_algo(algo)).load()


def _constructor_parameters(cls: type) -> set[str]:
    names: set[str] = set()
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        params = inspect.signature(init).parameters
        names.update(p for p, v in params.items() if v.kind not in (v.VAR_POSITIONAL, v.VAR_KEYWORD))
        if not any(v.kind == v.VAR_KEYWORD for v in params.values()):
            break
    return names - {"self", "policy", "env", "_init_setup_model"}


def _check_constructor_kwargs(algo: str, kwargs: Mapping[str, Any]) -> None:
    cls = model_class(algo)
    known = _constructor_parameters(cls)
    unknown = sorted(k for k in kwargs if k not in known)
    if unknown:
        raise ConfigError(f"unknown hyperparameter(s) {', '.join(unknown)} for {cls.__name__} ({algo})")


def load_hyperparams(
    algo: str,
    env: str = "two_arm_lift",
    path: str | os.PathLike | None = None,
    overrides: Mapping[str, Any] | Iterable[str] | None = None,
) -> ResolvedConfig:
    """Read the preset ``<algo>.yml`` (or ``path``), pick the entry of ``env``, apply ``overrides``, interpret.

    :param algo: a name of :mod:`sb3_aen.registry` (``aen_td3``, ``itd3``, ``aen_sac``, ``td3``).
    :param env: ``two_arm_lift`` / ``cooperative`` or the env id.
    :param path: a hyperparameter file in rl-zoo3's format (default: the shipped preset ``sb3_aen/presets/<algo>.yml``).
    :param overrides: ``{key: value}`` or ``["key=value", ...]`` (``--set``).
    """
    algo = check_algo(algo)
    env_id = ENVS[check_env(env)]
    file = Path(path) if path is not None else hyperparams_dir() / ALGOS[algo]["preset"]
    raw = read_hyperparams_file(file, env_id)
    if overrides is not None and not isinstance(overrides, Mapping):
        overrides = parse_overrides(overrides)
    raw = apply_overrides(raw, overrides)
    return resolve_hyperparams(algo, env_id, raw, source=str(file))
