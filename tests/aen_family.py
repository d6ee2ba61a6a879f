"""What every AEN algorithm's test module shares (issue 41: one template instead of four copies).

- :func:`model_maker`: ``make_model(env=None, **kwargs)`` for one algorithm on :class:`FixedPartnerEnv`
  with the small defaults the tests use (the module passes the algorithm's own extras).
- :func:`filled_model_fixture` and :func:`model_and_batch`: a module-scoped model whose buffer holds 200 real
  transitions, and a per-test copy whose ``replay_buffer.sample`` always returns one fixed batch, so a test can
  compare one gradient step with an independent computation. A module assigns
  ``filled_model = filled_model_fixture(make_model)`` and imports ``model_and_batch``.
- :class:`RecordEstimates`: the AEN estimate at collection time, step by step.
The algorithm-independent behaviours themselves are parametrized once, in ``tests/test_aen_family.py``.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_aen import ObservationLayout
from tests.fixed_partner_env import FixedPartnerEnv

LAYOUT = ObservationLayout(own=(0, 1), partners=[(1, 2)])


def model_maker(cls: type, **defaults: Any) -> Callable[..., Any]:
    """``make_model(env=None, **kwargs)``: ``cls`` on a FixedPartnerEnv, small nets, seed 0, ``defaults`` on top."""

    def make_model(env: Any = None, **kwargs: Any) -> Any:
        env = env or FixedPartnerEnv()
        params: dict[str, Any] = dict(
            observation_layout=LAYOUT,
            partner_action_space=env.partner_action_space,
            learning_starts=50,
            batch_size=32,
            policy_kwargs=dict(net_arch=[32, 32]),
            seed=0,
        )
        params.update(defaults)
        params.update(kwargs)
        return cls("MlpPolicy", env, **params)

    make_model.__doc__ = f"A small {cls.__name__} on FixedPartnerEnv (tests/aen_family.py)."
    return make_model


def filled_model_fixture(make_model: Callable[..., Any]) -> Any:
    """The module-scoped ``filled_model`` fixture: a model whose buffer holds 200 real transitions (no training)."""

    @pytest.fixture(scope="module")
    def filled_model() -> Any:
        model = make_model(learning_starts=10_000)
        model.learn(200)
        return model

    return filled_model


@pytest.fixture
def model_and_batch(filled_model: Any) -> tuple[Any, Any]:
    """A copy of ``filled_model`` whose buffer always returns one batch (seeded), and that batch."""
    model = copy.deepcopy(filled_model)
    th.manual_seed(123)
    np.random.seed(123)
    batch = model.replay_buffer.sample(32)
    model.replay_buffer.sample = lambda *a, **k: batch  # type: ignore[method-assign]
    return model, batch


def flat_params(module: th.nn.Module) -> th.Tensor:
    return th.cat([p.detach().flatten().clone() for p in module.parameters()])


def first_linear(module: th.nn.Module) -> th.nn.Linear:
    """The first Linear layer of a critic (CrossQ's critics start with a Batch Renorm layer)."""
    return next(m for m in module.modules() if isinstance(m, th.nn.Linear))


class RecordEstimates(BaseCallback):
    """Runs before SB3 stores each transition: the AEN's output then is the collection-time estimate."""

    def __init__(self) -> None:
        super().__init__()
        self.expected: list[np.ndarray] = []

    def _on_step(self) -> bool:
        with th.no_grad():
            obs = th.as_tensor(self.model._last_obs, dtype=th.float32)
            self.expected.append(self.model.policy.aen(obs).numpy().copy())
        return True
