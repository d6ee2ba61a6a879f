"""The force each gripper exerts on its pot handle (the paper's safety argument bounds it through delta).

Summed over the MuJoCo contacts between one gripper's geoms and the pot's geoms (``mujoco.mj_contactForce``:
normal and friction components in the contact frame, turned into the world frame), signed as the force *on the
pot*. Read after the control step, so it is the contact force of the step's last physics substep. The same
code reads both backends (they compile the same scene and share the geom names).
"""

from __future__ import annotations

import mujoco
import numpy as np


class HandleForces:
    """Per-gripper 3-D linear contact force on the pot (N, world frame) in one model/data pair."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, pot_body: int) -> None:
        self.model, self.data = model, data
        owner = np.full(model.ngeom, -1)  # 0 / 1: a geom of gripper 0 / 1; 2: the pot's; -1: anything else
        for g in range(model.ngeom):
            name = model.geom(g).name
            if name.startswith("gripper0_"):
                owner[g] = 0
            elif name.startswith("gripper1_"):
                owner[g] = 1
        owner[model.geom_bodyid == pot_body] = 2
        self.owner = owner
        self._f6 = np.zeros(6)

    def read(self) -> np.ndarray:
        """(2, 3): the force gripper 0 (``left``) and gripper 1 (``right``) exert on the pot, N, world frame."""
        forces = np.zeros((2, 3))
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            a, b = self.owner[c.geom1], self.owner[c.geom2]
            if {a, b} not in ({0, 2}, {1, 2}):
                continue
            mujoco.mj_contactForce(self.model, d, i, self._f6)
            # the contact frame's first row is the normal, pointing from geom1 to geom2; the force acts on geom2
            world = c.frame.reshape(3, 3).T @ self._f6[:3]
            gripper = a if b == 2 else b
            forces[gripper] += world if b == 2 else -world
        return forces
