"""Perturbed grasped starts (``init_noise=``): a bank of start states built once per configuration.

At ``init_noise=1.0`` each start draws, uniformly:

- the pot's position on the table: x and y within +-:data:`POT_SHIFT` (m) of the centre;
- the pot's yaw within +-:data:`POT_YAW` (rad) of the nominal rotation;
- for each arm, where its gripper holds the handle bar: +-:data:`GRIP_SHIFT` (m) along the bar (the bar is
  11 cm long; the fingers are 2 cm wide), which moves that arm's start joints independently of the other's.

``init_noise`` scales all three ranges (0 is the nominal start). The grasp is solved for each start: the grip
site is put in the same pose relative to its handle as in the nominal grasp (shifted along the bar), the arm's
joints come from the damped-least-squares IK of :mod:`.grasp`, and the fingers take the nominal closed
configuration, which fits because the grip is the same relative to the handle. The state then settles for
:data:`SETTLE_STEPS` control steps with the arms holding still, and is kept only if the pot is still held (it
did not move by more than :data:`MAX_SETTLE_DRIFT`). A start whose IK fails or that does not settle is
redrawn.

The bank (:data:`BANK_SIZE` starts) depends on the scene, the physics and grip settings and ``init_noise``;
it is cached on disk (``$SB3_AEN_CACHE_DIR`` or ``~/.cache/sb3_aen``) under a hash of all of them, so only the
first env of a configuration pays the ~5-20 s it takes to build.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import mujoco
import numpy as np

from sb3_aen.common.files import atomic_path
from sb3_aen.envs.two_arm_lift.grasp import SimState, solve_grasp_pose
from sb3_aen.envs.two_arm_lift.task import START_BANKS

POT_SHIFT = 0.03
"""m: half-range of the pot's x and y position at ``init_noise=1``."""
POT_YAW = 0.15
"""rad (8.6 deg): half-range of the pot's yaw at ``init_noise=1``."""
GRIP_SHIFT = 0.01
"""m: half-range of each gripper's position along its handle bar at ``init_noise=1``."""
BANK_SIZE = 256
"""Starts per bank; ``reset(seed=s)`` takes start ``s % BANK_SIZE``."""
SETTLE_STEPS = 2
MAX_SETTLE_DRIFT = 0.003  # m
BANK_VERSION = 2  # bump when the construction changes: old cache files are then ignored (2: files carry their key)
#: Draws without one settled start after which the build gives up (no start can meet such an init_noise).
HOPELESS_AFTER = 32


def cache_dir() -> Path:
    return Path(os.environ.get("SB3_AEN_CACHE_DIR") or Path.home() / ".cache" / "sb3_aen")


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _pot_qpos_adr(model: mujoco.MjModel, pot_body: int) -> int:
    joints = [j for j in range(model.njnt) if model.jnt_bodyid[j] == pot_body]
    if len(joints) != 1 or model.jnt_type[joints[0]] != mujoco.mjtJoint.mjJNT_FREE:
        raise RuntimeError("expected the pot to have one free joint")
    return int(model.jnt_qposadr[joints[0]])


class StartBank:
    """Grasped start states for one env configuration (see the module docstring).

    :param backend: a backend whose ``reset()`` restores the nominal start (its model, data, index, step).
    :param init_noise: scale of the ranges (> 0).
    :param key: text identifying the backend's configuration (scene, physics, grip) for the disk cache.
    :param bank: which bank (:data:`~sb3_aen.envs.two_arm_lift.task.START_BANKS`): its draws' seed.
    """

    def __init__(self, backend, init_noise: float, key: str, bank: str = "train") -> None:
        self.init_noise = float(init_noise)
        self.draw_seed = START_BANKS[bank]
        # the training bank keeps its original key, so the caches (and every start) from before banks had names stay
        self.key = f"{BANK_VERSION}|{BANK_SIZE}|{init_noise!r}|{key}" + ("" if bank == "train" else f"|bank={bank}")
        digest = hashlib.sha256(self.key.encode()).hexdigest()[:16]
        self.path = cache_dir() / "starts" / f"two_arm_lift_{digest}.npz"
        self.states = self._load(backend) or self._build(backend)

    def __len__(self) -> int:
        return len(self.states)

    def __getitem__(self, index: int) -> SimState:
        return self.states[index]

    # -- disk cache ----------------------------------------------------------------------------------
    _FIELDS = ("qpos", "qvel", "act", "ctrl", "qacc_warmstart")

    def _load(self, backend) -> list[SimState] | None:
        """The cached bank, or None (rebuilt) unless the file is whole, of this configuration and finite: a truncated
        or bit-flipped file, another configuration's bank copied under this name, arrays of another shape or type, or NaN
        states are never used."""
        try:
            with np.load(self.path, allow_pickle=False) as f:
                arrays = {k: f[k] for k in (*self._FIELDS, "time", "key")}
        except Exception:  # any unreadable cache (BadZipFile, EOFError, a CRC error...) is rebuilt
            return None
        if str(arrays["key"]) != self.key:
            return None
        if not self._fits(arrays, backend.model):
            return None
        return [
            SimState(**{k: arrays[k][i].copy() for k in self._FIELDS}, time=float(arrays["time"][i]))
            for i in range(BANK_SIZE)
        ]

    @staticmethod
    def _fits(arrays: dict[str, np.ndarray], model: mujoco.MjModel) -> bool:
        """Every field is a finite float array of exactly one row per start and the model's width: a narrower
        array would be broadcast over the state by ``SimState.restore`` (one velocity for every joint), a shorter
        one would fail mid-load, and a complex or text one would be cast (dropping a NaN with the imaginary part)."""
        widths = {"qpos": model.nq, "qvel": model.nv, "act": model.na, "ctrl": model.nu, "qacc_warmstart": model.nv}
        shapes = {**{k: (BANK_SIZE, n) for k, n in widths.items()}, "time": (BANK_SIZE,)}
        return all(arrays[k].shape == shape and arrays[k].dtype == np.float64 and bool(np.all(np.isfinite(arrays[k])))
                   for k, shape in shapes.items())

    def _save(self, states: list[SimState]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {k: np.stack([getattr(s, k) for s in states]) for k in self._FIELDS}
        # written under a unique name and renamed: a concurrent reader never sees half a file
        with atomic_path(self.path) as tmp:
            np.savez(tmp, **arrays, time=np.array([s.time for s in states]), key=np.array(self.key))

    # -- construction --------------------------------------------------------------------------------
    def _build(self, backend) -> list[SimState]:
        rng = np.random.default_rng(self.draw_seed)
        states: list[SimState] = []
        attempts = 0
        while len(states) < BANK_SIZE:
            attempts += 1
            if attempts > HOPELESS_AFTER and not states:
                raise ValueError(f"init_noise={self.init_noise:g}: none of {HOPELESS_AFTER} perturbed starts settled into "
                                 "a grasp; the perturbation is too large for any start (1.0 is the documented scale)")
            if attempts > 4 * BANK_SIZE:
                raise RuntimeError(f"could not build perturbed starts at init_noise={self.init_noise} "
                                   f"({len(states)} of {BANK_SIZE} settled in {attempts - 1} attempts)")
            state = self._draw(backend, rng)
            if state is not None:
                states.append(state)
        backend.reset()
        try:
            self._save(states)
        except OSError:  # a read-only home: the bank still works, it is just rebuilt next time
            pass
        return states

    def _draw(self, backend, rng: np.random.Generator) -> SimState | None:
        model, data, index = backend.model, backend.data, backend.index
        s = self.init_noise
        shift = rng.uniform(-POT_SHIFT, POT_SHIFT, 2) * s
        yaw = rng.uniform(-POT_YAW, POT_YAW) * s
        along = rng.uniform(-GRIP_SHIFT, GRIP_SHIFT, 2) * s
        backend.reset()  # the nominal grasped start
        nominal = SimState.capture(data)
        pot_adr = _pot_qpos_adr(model, index.pot_body)
        handle_pos = data.site_xpos[index.handle_site].copy()
        handle_rot = data.site_xmat[index.handle_site].reshape(2, 3, 3).copy()
        grip_pos = data.site_xpos[index.grip_site].copy()
        grip_rot = data.site_xmat[index.grip_site].reshape(2, 3, 3).copy()

        # move the pot: rotate about its vertical axis through its origin, then shift
        qpos = nominal.qpos.copy()
        pot_pos0 = qpos[pot_adr : pot_adr + 3].copy()
        turn = np.empty(9)
        mujoco.mju_quat2Mat(turn, _yaw_quat(yaw))
        turn = turn.reshape(3, 3)
        new_quat = np.empty(4)
        mujoco.mju_mulQuat(new_quat, _yaw_quat(yaw), qpos[pot_adr + 3 : pot_adr + 7])
        qpos[pot_adr : pot_adr + 3] = pot_pos0 + np.array([shift[0], shift[1], 0.0])
        qpos[pot_adr + 3 : pot_adr + 7] = new_quat

        # each grip site keeps its pose relative to its handle (shifted along the bar)
        for robot in (0, 1):
            rel_pos = handle_rot[robot].T @ (grip_pos[robot] - handle_pos[robot])
            rel_rot = handle_rot[robot].T @ grip_rot[robot]
            new_handle_rot = turn @ handle_rot[robot]
            new_handle_pos = turn @ (handle_pos[robot] - pot_pos0) + pot_pos0 + np.array([shift[0], shift[1], 0.0])
            target_pos = new_handle_pos + new_handle_rot @ (rel_pos + np.array([along[robot], 0.0, 0.0]))
            target_rot = new_handle_rot @ rel_rot
            try:
                q = solve_grasp_pose(
                    model, qpos[index.arm_qpos[robot]], qpos, robot=robot, target=(target_pos, target_rot)
                )
            except RuntimeError:
                return None
            qpos[index.arm_qpos[robot]] = q
        start = SimState(
            qpos=qpos,
            qvel=np.zeros_like(nominal.qvel),
            act=backend.start_act(qpos),
            ctrl=nominal.ctrl.copy(),
            qacc_warmstart=np.zeros_like(nominal.qacc_warmstart),
            time=nominal.time,
        )
        start.restore(model, data)
        pot_before = data.xpos[index.pot_body].copy()
        for _ in range(SETTLE_STEPS):
            if not backend.step(np.zeros((2, 6))):
                return None
        if np.linalg.norm(data.xpos[index.pot_body] - pot_before) > MAX_SETTLE_DRIFT:
            return None
        return SimState.capture(data)
