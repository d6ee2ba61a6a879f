"""Grip margin of the two-arm lift per physics x grip setting: heavier pots, a turned gripper, and the cost.

For each combination of ``physics=`` (``reference``: robosuite's 2 ms Euler, 125 substeps per 4 Hz control step;
``fast``: 10 ms implicitfast, 25 substeps) and ``grip=`` (``reference``: robosuite's contacts; ``holding``:
MuJoCo's noslip pass, 5 iterations) the scripted reference lift (:class:`~sb3_aen.envs.two_arm_lift.ScriptedLift`)
runs from the nominal grasped start, 200 control steps, and this script measures:

(a) **mass margin**: the heaviest pot the lift still holds. The pot's mass (and inertia) is scaled by
    ``randomize={"mass": (s, s)}`` with s = 1.0, 1.1, 1.2, ... up to ``--max-mass`` (4.0); the search stops at the
    first s that is not a success (pot above 1.3 m at step 200, no safety stop, no simulation blow-up).

(b) **rotation margin**: the largest extra turn of one gripper the lift survives. A constant extra velocity is added
    to the wrist_1 joint of one arm (``--arm``, default ``left``; the third entry of its 3-dim action) during the
    nominal lift's climb (the first N steps, N measured on the unturned lift of the same combination), sized so that
    the gripper has turned by theta when the climb ends; theta = 2, 4, ... up to ``--max-theta`` (40) degrees, the
    search stops at the first failure. Actions stay clipped to +-0.04 rad/s; what the clip removes is not applied
    and not counted. Two variants (``--wrist-mode``):

    - ``held`` (default): the scripted lift's own feedback keeps the grip site on its path and holds the gripper's
      orientation at the *turned* reference (its start orientation rotated by the extra wrist angle applied so far,
      about the wrist_1 axis, fixed in the world because the pan joint is held): the feedback neither undoes the
      extra turn nor lets the grip point swing, so the only change to the lift is the gripper rotating about its
      grip site, as a learned policy that keeps the safety limit but turns a wrist does;
    - ``raw``: the controller sees the turned arm's wrist_1 angle minus the extra (it acts as if there were no
      extra), so every other joint command is the unturned lift's: the grip site swings with the wrist (it is
      0.26 m from the wrist_1 axis) and the safety limit (2 cm on the gripper distance) trips after a few degrees.

    Each step logs, per gripper, the sum of the normal contact forces between that gripper's geoms (names
    ``gripper0_*`` / ``gripper1_*``) and the pot's (body ``pot_root``), from ``mujoco.mj_contactForce``; and the
    pot's slip relative to the gripper: the change since the start of the handle site's position expressed in the
    grip site's frame (mm), and the angle the handle turned in that frame (deg). For the first failing theta the
    report says at which step each gripper lost contact and how far the handle had slipped before.

(c) **cost**: control steps per second (this process's CPU time, one core) of ``env.step`` under the scripted lift,
    the four combinations stepped interleaved in one process.

Usage (pin to one core; about 6.5 minutes of CPU time on one core of a 2-core x86-64 VM with the defaults)::

    MUJOCO_GL=osmesa taskset -c 0 python benchmarks/probe_grip.py --out docs/results/grip_margin_tables.md
    python benchmarks/probe_grip.py --combos fast/reference,fast/holding --max-theta 20   # quick
    python benchmarks/probe_grip.py --skip-mass --wrist-mode raw                          # the swinging variant
    python benchmarks/probe_grip.py --skip-mass --signs=-1,1                               # both turn directions

Markdown tables go to stdout (and to ``--out FILE``); ``--trace-csv FILE`` writes the per-step log of every first
failing theta episode (and of the last passing one before it).
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import sys
import time
from dataclasses import dataclass, field

os.environ.setdefault("MUJOCO_GL", "osmesa")
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from sb3_aen.common.files import atomic_path  # noqa: E402
from sb3_aen.envs.two_arm_lift import ScriptedLift, parallel_env  # noqa: E402
from sb3_aen.envs.two_arm_lift.task import AGENTS, MAX_JOINT_SPEED  # noqa: E402

COMBOS = (("reference", "reference"), ("reference", "holding"), ("fast", "reference"), ("fast", "holding"))
WRIST_1 = 2  # index of wrist_1 in an agent's 3-dim action (shoulder_lift, elbow, wrist_1)
WRIST_1_JOINT = 3  # index of wrist_1 in an agent's 6 joint angles / SceneIndex rows


def make_env(physics: str, grip: str, mass: float = 1.0):
    """The lift with a fixed pot-mass scale (``randomize`` with ``low == high``)."""
    return parallel_env(physics=physics, grip=grip, randomize={"mass": (mass, mass)})


# -- contact and slip measurements --------------------------------------------------------------------------------
class GripMonitor:
    """Per-gripper normal contact force on the pot, and the pot handle's slip in the grip site's frame."""

    def __init__(self, env) -> None:
        model = env.model
        self.model, self.data, self.index = model, env.backend.data, env.backend.index
        owner = np.full(model.ngeom, -1)  # 0 / 1: geom of gripper 0 / 1; 2: geom of the pot; -1: other
        for g in range(model.ngeom):
            name = model.geom(g).name
            if name.startswith("gripper0_"):
                owner[g] = 0
            elif name.startswith("gripper1_"):
                owner[g] = 1
        owner[model.geom_bodyid == self.index.pot_body] = 2
        self.owner = owner
        self._f6 = np.zeros(6)
        self._rel0: list[tuple[np.ndarray, np.ndarray]] = []

    def start(self) -> None:
        """Record the handles' poses in the grip frames (call right after reset)."""
        self._rel0 = [self._relative(r) for r in (0, 1)]

    def _relative(self, robot: int) -> tuple[np.ndarray, np.ndarray]:
        d, ix = self.data, self.index
        rg = d.site_xmat[ix.grip_site[robot]].reshape(3, 3)
        rh = d.site_xmat[ix.handle_site[robot]].reshape(3, 3)
        pos = rg.T @ (d.site_xpos[ix.handle_site[robot]] - d.site_xpos[ix.grip_site[robot]])
        return pos, rg.T @ rh

    def normal_forces(self) -> np.ndarray:
        """(2,) sum of normal forces (N) between each gripper's geoms and the pot's geoms."""
        forces = np.zeros(2)
        d = self.data
        for i in range(d.ncon):
            a, b = self.owner[d.contact.geom1[i]], self.owner[d.contact.geom2[i]]
            if {a, b} in ({0, 2}, {1, 2}):
                mujoco.mj_contactForce(self.model, d, i, self._f6)
                forces[min(a, b)] += self._f6[0]
        return forces

    def slip(self) -> tuple[np.ndarray, np.ndarray]:
        """(2,) handle displacement in the grip frame since the start (m), (2,) handle rotation in it (rad)."""
        dist, angle = np.zeros(2), np.zeros(2)
        for r in (0, 1):
            pos, rot = self._relative(r)
            pos0, rot0 = self._rel0[r]
            dist[r] = np.linalg.norm(pos - pos0)
            angle[r] = rotation_angle(rot0.T @ rot)
        return dist, angle


def rotation_angle(rot: np.ndarray) -> float:
    """Angle (rad) of a rotation matrix."""
    return float(np.arccos(np.clip((np.trace(rot) - 1.0) / 2.0, -1.0, 1.0)))


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    quat, mat = np.empty(4), np.empty(9)
    mujoco.mju_axisAngle2Quat(quat, axis, angle)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


# -- one scripted episode -------------------------------------------------------------------------------------------
@dataclass
class Episode:
    success: bool
    safety_stop: bool
    unstable: bool
    steps: int
    final_height: float
    max_height: float
    turned_deg: float  # the turned arm's gripper: rotation of its grip frame from the start, at the episode's end
    extra_deg: float  # extra wrist_1 angle actually applied (after the clip)
    climb_steps: int  # steps until the turned arm's grip site had climbed the scripted lift's height (0: never)
    extra_until: int  # the step in which the last of the extra was applied (0: none)
    max_tilt_deg: float
    trace: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def outcome(self) -> str:
        if self.unstable:
            return "sim unstable"
        if self.safety_stop:
            return f"safety stop at step {self.steps}"
        return "held" if self.success else ("dropped" if self.max_height > 1.3 else "not lifted")


def run_episode(env, extra_deg: float = 0.0, arm: str = "left", climb_steps: int = 0, mode: str = "held",
                log: bool = False) -> Episode:
    """The scripted lift from the nominal start, with ``extra_deg`` of extra wrist_1 rotation on ``arm`` added at
    the constant rate ``extra_deg / climb_steps`` per control step until all of it is applied (the clip at +-0.04
    rad/s can make that take longer than ``climb_steps``); see the module docstring for ``mode``."""
    if mode not in ("held", "raw"):
        raise ValueError(f"mode must be 'held' or 'raw', got {mode!r}")
    robot = AGENTS.index(arm)
    dt = 1.0 / env.config.control_freq
    omega = np.radians(extra_deg) / (climb_steps * dt) if extra_deg else 0.0  # rad/s
    data, index = env.backend.data, env.backend.index
    obs, _ = env.reset()
    controller = ScriptedLift(env.model)
    controller.reset()
    monitor = GripMonitor(env) if log else None
    if monitor is not None:
        monitor.start()
    site = index.grip_site[robot]
    wrist_axis = data.xaxis[index.arm_joint[robot][WRIST_1_JOINT]].copy()  # fixed while the pan joint is held
    grip_start = data.site_xmat[site].reshape(3, 3).copy()
    z0 = float(data.site_xpos[site, 2])
    applied = 0.0  # rad of extra wrist_1 applied so far (after the clip)
    turned, climbed_at, extra_until = 0.0, 0, 0
    rows: dict[str, list] = {k: [] for k in ("height", "force", "slip", "slip_angle", "wrist_cmd", "turned")}
    heights: list[float] = []
    info: dict = {}
    max_tilt = 0.0
    for step in range(env.config.horizon):
        actions = _scripted_actions(controller, obs, arm, mode, applied, wrist_axis)
        act = np.asarray(actions[arm], dtype=float).copy()
        remaining = np.radians(extra_deg) - applied  # the extra goes on until it is all applied
        if omega and abs(remaining) > 1e-9:
            nominal = act[WRIST_1]
            extra = omega if abs(omega * dt) <= abs(remaining) else remaining / dt
            act[WRIST_1] = np.clip(nominal + extra, -MAX_JOINT_SPEED, MAX_JOINT_SPEED)
            applied += (act[WRIST_1] - nominal) * dt
            extra_until = step + 1
        actions[arm] = np.clip(act, -MAX_JOINT_SPEED, MAX_JOINT_SPEED).astype(np.float32)
        obs, _, term, trunc, infos = env.step(actions)
        info = infos["left"]
        heights.append(info["pot_height"])
        max_tilt = max(max_tilt, info["tilt"])
        turned = rotation_angle(grip_start.T @ data.site_xmat[site].reshape(3, 3))
        if not climbed_at and data.site_xpos[site, 2] - z0 >= controller.lift - 1e-3:
            climbed_at = step + 1
        if monitor is not None:
            slip, slip_angle = monitor.slip()
            rows["height"].append(info["pot_height"])
            rows["force"].append(monitor.normal_forces())
            rows["slip"].append(slip)
            rows["slip_angle"].append(slip_angle)
            rows["wrist_cmd"].append(float(actions[arm][WRIST_1]))
            rows["turned"].append(turned)
        if term["left"] or trunc["left"]:
            break
    return Episode(
        success=bool(info.get("is_success", False)),
        safety_stop=bool(info.get("safety_stop", False)),
        unstable=bool(info.get("sim_unstable", False)),
        steps=len(heights),
        final_height=float(heights[-1]),
        max_height=float(max(heights)),
        turned_deg=float(np.degrees(turned)),
        extra_deg=float(np.degrees(applied)),
        climb_steps=climbed_at,
        extra_until=extra_until,
        max_tilt_deg=float(np.degrees(max_tilt)),
        trace={k: np.asarray(v) for k, v in rows.items()} if log else {},
    )


def _scripted_actions(controller: ScriptedLift, obs: dict, arm: str, mode: str, applied: float,
                      wrist_axis: np.ndarray) -> dict[str, np.ndarray]:
    """The scripted lift's actions with ``applied`` rad of extra wrist_1 turn on ``arm`` made invisible to it:
    ``raw`` hides the turn from the controller's input, ``held`` turns its orientation reference by as much."""
    seen = {a: np.asarray(o, dtype=float).copy() for a, o in obs.items()}
    if mode == "raw":
        seen[arm][WRIST_1_JOINT] -= applied  # the controller acts as if the wrist had not turned
    elif arm in controller._start:  # held: the orientation reference turns with the extra applied so far
        # (ScriptedLift keeps {agent: (start position, start orientation)}; the unturned start is kept beside it)
        pos0, _ = controller._start[arm]
        controller._start[arm] = (pos0, axis_rotation(wrist_axis, applied) @ controller.unturned_start)
    actions = controller(seen)
    if not hasattr(controller, "unturned_start"):
        controller.unturned_start = controller._start[arm][1].copy()  # its start orientation (own kinematics)
    return actions


# -- the searches -------------------------------------------------------------------------------------------------
def mass_search(physics: str, grip: str, max_mass: float, step: float = 0.1) -> list[tuple[float, Episode]]:
    """(scale, episode) for scales 1.0, 1.1, ... up to and including the first failure (or ``max_mass``)."""
    results = []
    for k in range(round((max_mass - 1.0) / step) + 1):
        scale = round(1.0 + k * step, 6)
        env = make_env(physics, grip, scale)
        episode = run_episode(env)
        env.close()
        results.append((scale, episode))
        if not episode.success:
            break
    return results


def theta_search(env, climb_steps: int, sign: float, arm: str, mode: str, max_theta: float, step: float = 2.0,
                 ) -> list[tuple[float, Episode]]:
    """(theta, logged episode) for theta = step, 2 step, ... up to and including the first failure."""
    results = []
    for k in range(1, round(max_theta / step) + 1):
        theta = k * step
        episode = run_episode(env, sign * theta, arm=arm, climb_steps=climb_steps, mode=mode, log=True)
        results.append((theta, episode))
        if not episode.success:
            break
    return results


def diagnose(episode: Episode, robot: int) -> dict[str, object]:
    """When each gripper lost contact with the pot, and how far the handle had slipped in it before."""
    tr = episode.trace
    out: dict[str, object] = {}
    for r in (0, 1):
        no_contact = np.flatnonzero(tr["force"][:, r] <= 0.0)
        lost = int(no_contact[0]) if no_contact.size else None  # index of the first step without contact
        before = slice(0, lost if lost is not None else len(tr["force"]))
        out[f"lost{r}"] = None if lost is None else lost + 1
        last = (lost - 1) if lost else len(tr["force"]) - 1
        out[f"slip{r}"] = 1000 * float(tr["slip"][last, r]) if last >= 0 else 0.0
        out[f"slip_max{r}"] = 1000 * float(tr["slip"][before, r].max()) if last >= 0 else 0.0
        out[f"angle{r}"] = float(np.degrees(tr["slip_angle"][last, r])) if last >= 0 else 0.0
        out[f"force{r}"] = float(tr["force"][last, r]) if last >= 0 else 0.0
        out[f"force_start{r}"] = float(tr["force"][0, r])
    out["turned_at_loss"] = None
    lost_turned = out[f"lost{robot}"]
    if lost_turned is not None:
        out["turned_at_loss"] = float(np.degrees(tr["turned"][max(int(lost_turned) - 2, 0)]))
    return out


# -- cost ---------------------------------------------------------------------------------------------------------
def time_combos(combos, episodes: int) -> dict[tuple[str, str], tuple[float, float, int]]:
    """CPU and wall seconds of ``env.step`` and steps taken per combination, the combinations stepped interleaved
    (step k of every combination, then step k + 1, ...) under their own closed-loop scripted lift."""
    envs = {c: make_env(*c) for c in combos}
    spent = {c: [0.0, 0.0, 0] for c in combos}
    for _ in range(episodes):
        state = {}
        for c, env in envs.items():
            obs, _ = env.reset()
            controller = ScriptedLift(env.model)
            state[c] = [obs, controller]
        for _step in range(200):
            for c, env in envs.items():
                if not env.agents:
                    continue
                obs, controller = state[c]
                actions = controller(obs)
                wall, cpu = time.perf_counter(), time.process_time()
                obs, *_ = env.step(actions)
                spent[c][1] += time.perf_counter() - wall
                spent[c][0] += time.process_time() - cpu
                spent[c][2] += 1
                state[c][0] = obs
    for env in envs.values():
        env.close()
    return {c: (v[0], v[1], v[2]) for c, v in spent.items()}


# -- report -------------------------------------------------------------------------------------------------------
def _label(combo: tuple[str, str]) -> str:
    return f"{combo[0]} / {combo[1]}"


def _opt(x: object, fmt: str = "{}") -> str:
    return "-" if x is None else fmt.format(x)


def main(argv: list[str] | None = None) -> int:  # noqa: C901 - one section after the other
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--combos", default=",".join(f"{p}/{g}" for p, g in COMBOS),
                        help="physics/grip pairs, comma-separated (default: all four)")
    parser.add_argument("--max-mass", type=float, default=4.0, help="largest pot-mass scale tried (steps of 0.1)")
    parser.add_argument("--max-theta", type=float, default=40.0, help="largest extra gripper turn tried (deg)")
    parser.add_argument("--theta-step", type=float, default=2.0, help="step of the turn search (deg)")
    parser.add_argument("--signs", default="-1",
                        help="turn directions (sign of the extra wrist_1 velocity), comma-separated, e.g. -1,1; "
                        "default -1: the lift itself drives wrist_1 at up to +0.038 rad/s, so a + extra is mostly "
                        "clipped during the climb and lands later")
    parser.add_argument("--arm", choices=AGENTS, default="left", help="which arm's wrist turns")
    parser.add_argument("--wrist-mode", choices=("held", "raw"), default="held", help="see the module docstring")
    parser.add_argument("--cost-episodes", type=int, default=1, help="episodes per combination timed for (c)")
    parser.add_argument("--skip-mass", action="store_true", help="skip (a)")
    parser.add_argument("--skip-theta", action="store_true", help="skip (b)")
    parser.add_argument("--skip-cost", action="store_true", help="skip (c)")
    parser.add_argument("--out", help="also write the tables to this markdown file")
    parser.add_argument("--trace-csv", help="write the per-step logs of the first failing (and last passing) "
                        "theta episodes to this CSV file")
    args = parser.parse_args(argv)
    combos = []
    for item in args.combos.split(","):
        physics, _, grip = item.strip().partition("/")
        combos.append((physics, grip or "reference"))
    signs = [float(x) for x in args.signs.split(",")]
    robot = AGENTS.index(args.arm)

    lines: list[str] = []

    def emit(text: str = "") -> None:
        print(text, flush=True)
        lines.append(text)

    t_start, c_start = time.perf_counter(), time.process_time()
    try:
        affinity = sorted(os.sched_getaffinity(0))
    except AttributeError:
        affinity = []
    emit(f"<!-- probe_grip: {platform.processor() or platform.machine()}, CPU affinity {affinity}, python "
         f"{sys.version.split()[0]}, mujoco {mujoco.__version__}, load average {os.getloadavg()[0]:.1f}; "
         f"command: probe_grip.py {' '.join(argv if argv is not None else sys.argv[1:])} -->")
    emit()

    if not args.skip_mass:
        emit("### (a) Mass margin: heaviest pot the scripted lift keeps above 1.3 m to step 200")
        emit()
        emit("| physics / grip | heaviest passing mass scale | its final height (m) | first failing scale | "
             "its max / final height (m) | how it failed |")
        emit("|---|---:|---:|---:|---:|---|")
        for combo in combos:
            results = mass_search(*combo, max_mass=args.max_mass)
            passing = [(s, e) for s, e in results if e.success]
            failing = [(s, e) for s, e in results if not e.success]
            best = passing[-1] if passing else None
            fail = failing[0] if failing else None
            emit(f"| {_label(combo)} | {_opt(best and best[0], '{:.1f}')} "
                 f"({_opt(best and best[0] * 1.212, '{:.2f}')} kg) | {_opt(best and best[1].final_height, '{:.3f}')} | "
                 f"{_opt(fail and fail[0], '{:.1f}')} | "
                 + (f"{fail[1].max_height:.3f} / {fail[1].final_height:.3f} | {fail[1].outcome()} |" if fail else
                    f"- | none up to {args.max_mass:.1f} |"))
            heights = ", ".join(f"x{s:.1f}: {e.final_height:.3f}" for s, e in results)
            lines.append(f"<!-- {_label(combo)} final heights: {heights} -->")
            print(f"    final heights: {heights}", flush=True)
        emit()

    traces: list[tuple[str, Episode]] = []
    if not args.skip_theta:
        emit(f"### (b) Rotation margin: extra turn of the {args.arm} gripper (wrist_1, mode '{args.wrist_mode}') "
             "the scripted lift survives")
        emit()
        emit("| physics / grip | direction | largest passing theta (deg) | turned (deg, measured) | its final height (m) "
             "| max handle slip in the fingers (mm, left / right) | first failing theta | its outcome |")
        emit("|---|---|---:|---:|---:|---:|---:|---|")
        diagnoses, nominals = [], []
        for combo in combos:
            env = make_env(*combo)
            nominal = run_episode(env, log=True)
            climb = nominal.climb_steps or 175
            tr = nominal.trace
            nominals.append(f"{_label(combo)}: climb {climb} steps, final {nominal.final_height:.3f} m, handle slip "
                            f"{1000 * tr['slip'][-1, 0]:.1f} / {1000 * tr['slip'][-1, 1]:.1f} mm, normal force "
                            f"{tr['force'][-1, 0]:.0f} / {tr['force'][-1, 1]:.0f} N at step 200")
            for sign in signs:
                results = theta_search(env, climb, sign, args.arm, args.wrist_mode, args.max_theta, args.theta_step)
                passing = [(t, e) for t, e in results if e.success]
                failing = [(t, e) for t, e in results if not e.success]
                best = passing[-1] if passing else None
                fail = failing[0] if failing else None
                direction = "wrist_1 -" if sign < 0 else "wrist_1 +"
                slip = (f"{1000 * best[1].trace['slip'][:, 0].max():.1f} / {1000 * best[1].trace['slip'][:, 1].max():.1f}"
                        if best else "-")
                emit(f"| {_label(combo)} | {direction} | {_opt(best and best[0], '{:.0f}')} | "
                     f"{_opt(best and best[1].turned_deg, '{:.1f}')} | {_opt(best and best[1].final_height, '{:.3f}')} | "
                     f"{slip} | {_opt(fail and fail[0], '{:.0f}')} | "
                     + (f"{fail[1].outcome()} (max {fail[1].max_height:.3f} m, final {fail[1].final_height:.3f} m) |"
                        if fail else f"held up to {args.max_theta:.0f} |"))
                if fail:
                    diagnoses.append((combo, direction, fail, diagnose(fail[1], robot)))
                    if best:
                        traces.append((f"{_label(combo)} {direction} {best[0]:.0f} deg (pass)", best[1]))
                    traces.append((f"{_label(combo)} {direction} {fail[0]:.0f} deg (fail)", fail[1]))
            env.close()
        emit()
        emit("Unturned lift of each combination (the reference for theta): " + "; ".join(nominals) + ".")
        emit()
        if diagnoses:
            emit("First failing theta, per gripper (0 = left, 1 = right): the step at which its normal contact force "
                 "on the pot first drops to 0, and at the step before: handle slip in the grip frame (mm, max so "
                 "far in brackets), handle rotation in the grip frame (deg), normal force (N; at step 1 in brackets).")
            emit()
            emit("| physics / grip | direction | theta | outcome | turned gripper's turn at loss (deg) "
                 "| left: contact lost at step | slip (max) mm | handle turn deg | force N | right: contact lost at step "
                 "| slip (max) mm | handle turn deg | force N |")
            emit("|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
            for combo, direction, (theta, ep), d in diagnoses:
                cells = []
                for r in (0, 1):
                    cells += [_opt(d[f"lost{r}"]), f"{d[f'slip{r}']:.1f} ({d[f'slip_max{r}']:.1f})",
                              f"{d[f'angle{r}']:.1f}", f"{d[f'force{r}']:.1f} ({d[f'force_start{r}']:.1f})"]
                emit(f"| {_label(combo)} | {direction} | {theta:.0f} | {ep.outcome()} | "
                     f"{_opt(d['turned_at_loss'], '{:.1f}')} | " + " | ".join(cells) + " |")
            emit()

    if not args.skip_cost:
        emit("### (c) Cost: control steps/s of env.step under the scripted lift (CPU time, one core, interleaved)")
        emit()
        spent = time_combos(combos, args.cost_episodes)
        ref = spent.get(("reference", "reference"))
        emit("| physics / grip | substeps per control step | steps/s (CPU) | vs reference / reference | "
             "steps/s (wall) |")
        emit("|---|---:|---:|---:|---:|")
        for combo in combos:
            cpu, wall, n = spent[combo]
            rate = n / cpu
            vs = f"{rate / (ref[2] / ref[0]):.2f}x" if ref else "-"
            emit(f"| {_label(combo)} | {25 if combo[0] == 'fast' else 125} | {rate:.1f} | {vs} | {n / wall:.1f} |")
        emit()

    emit(f"<!-- total: {time.perf_counter() - t_start:.0f} s wall, {time.process_time() - c_start:.0f} s CPU -->")
    if args.out:
        with atomic_path(args.out) as tmp, open(tmp, "w") as f:
            f.write("\n".join(lines) + "\n")
    if args.trace_csv and traces:
        with atomic_path(args.trace_csv) as tmp, open(tmp, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["episode", "step", "pot_height", "force_left_N", "force_right_N", "slip_left_mm",
                             "slip_right_mm", "handle_turn_left_deg", "handle_turn_right_deg", "wrist_cmd",
                             "gripper_turn_deg"])
            for label, ep in traces:
                tr = ep.trace
                for k in range(len(tr["height"])):
                    writer.writerow([label, k + 1, f"{tr['height'][k]:.4f}", f"{tr['force'][k, 0]:.2f}",
                                     f"{tr['force'][k, 1]:.2f}", f"{1000 * tr['slip'][k, 0]:.2f}",
                                     f"{1000 * tr['slip'][k, 1]:.2f}", f"{np.degrees(tr['slip_angle'][k, 0]):.2f}",
                                     f"{np.degrees(tr['slip_angle'][k, 1]):.2f}", f"{tr['wrist_cmd'][k]:.4f}",
                                     f"{np.degrees(tr['turned'][k]):.2f}"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
