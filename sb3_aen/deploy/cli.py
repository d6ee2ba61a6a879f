"""``sb3-aen export`` and ``sb3-aen deploy``: parsers and handlers the main ``sb3-aen`` command mounts.

Mounting (in ``sb3_aen/cli.py``)::

    from sb3_aen.deploy.cli import add_deploy_parser, add_export_parser
    add_export_parser(subparsers)
    add_deploy_parser(subparsers)
    ...
    args = parser.parse_args(argv)
    return args.func(args)

Each handler returns an exit status: 0 on success, 1 when a replay ran but failed its check (pot not
above the success height, or a safety stop), 2 for bad input (after printing one ``error:`` line).
Nothing here imports torch at import time: ``export`` imports :mod:`sb3_aen.export` when it runs (the one lazy
import, to keep ``sb3-aen --help`` and the robot-side ``deploy`` fast and free of torch).
``python -m sb3_aen.deploy.cli {export,deploy} ...`` works too.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any, cast

from sb3_aen import pretrained
from sb3_aen.deploy import robots
from sb3_aen.deploy.force import ForceCalibrationError
from sb3_aen.deploy.controller import build_controller, replay_in_sim, sim_env_kwargs_for
from sb3_aen.deploy.interpolator import tick_ratio
from sb3_aen.deploy.kinematics import DEFAULT_GAP_DELTA, load_calibration
from sb3_aen.deploy.manifest import MANIFEST_NAME, ManifestError
from sb3_aen.deploy.outputs import DeployOutput
from sb3_aen.deploy.policy import TeamPolicy
from sb3_aen.deploy.runlog import plot_runs
from sb3_aen.deploy.safety import SafetyLimits

AGENT_NAMES = ("left", "right")
TEAM_MANIFEST_FORMAT = "sb3_aen.team"  # sb3_aen.multiagent.team_checkpoint.MANIFEST_FORMAT (that module imports SB3)


class CliError(Exception):
    """Bad input: printed as one line, exit status 2."""


def _fail(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


# -- export ------------------------------------------------------------------------------------------
def add_export_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``export RUN --out DIR`` to an argparse subparsers object."""
    p = subparsers.add_parser(
        "export",
        help="turn trained zip checkpoints into ONNX + manifest for the standalone controller",
        description="Export the actor of a TD3/AEN-TD3 checkpoint (a zip), or of every agent of a team "
        "(a run folder, or any team folder Coordinator.save wrote, whatever its agents are called), to ONNX plus a "
        "JSON manifest that `sb3-aen deploy` loads without torch or SB3. The export is checked against "
        "model.predict on random observations. Python: sb3_aen.export.export_team(FOLDER, OUT, fields=...) takes "
        "the same folder and --fields values.",
    )
    p.add_argument("run", type=pretrained.run_argument,
                   help="a zip checkpoint (or pretrained:aen_td3), a team folder (Coordinator.save's: manifest.json "
                   "and one zip per agent, of any names), a run folder holding one (team/), a folder with left.zip and "
                   "right.zip, or one zip")
    p.add_argument("--out", required=True, help="destination folder (must not exist unless --overwrite)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing export folder")
    p.add_argument("--policy-rate", type=float, default=4.0, help="rate the policy was trained at, Hz (default 4)")
    p.add_argument("--fields", choices=("auto", "two_arm_lift", "generic"), default="auto",
                   help="how observation/action map to the robot: two_arm_lift (joint angles per arm, 3 velocities "
                        "per arm), generic (plain vectors; cannot drive a robot), auto (two_arm_lift if the shapes fit)")
    p.add_argument("--parity-samples", type=int, default=512, help="random observations for the parity check (0: skip)")
    p.add_argument("--force-limit", type=_force_limit_arg, default=None, metavar="N|off",
                   help="force limit the controller enforces by default, newtons (manifest force_limit_n; default: the "
                        "one the run was trained or fine-tuned with, none if it had none; 'off': none)")
    p.set_defaults(func=run_export)
    return p


def _is_positive(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0


def _trained_env_kwargs(run: Path) -> dict[str, Any]:
    """The env kwargs the run was trained (or last fine-tuned) with, from its ``config.json``; {} if none is found.

    Looked up beside the zip or team folder and one folder up (a run folder holds ``team/left.zip``).
    """
    start = run.parent if run.is_file() else run
    for folder in (start, start.parent):
        path = folder / "config.json"
        if path.is_file():
            try:
                env_kwargs = json.loads(path.read_text()).get("env_kwargs")
            except (ValueError, AttributeError, OSError):
                return {}  # not a run's config: the export goes on without the trained limits
            return dict(env_kwargs) if isinstance(env_kwargs, dict) else {}
    return {}


def _team_checkpoint_members(folder: Path) -> dict[str, Path] | None:
    """``{agent: zip}`` of a team checkpoint folder (``manifest.json`` of the team format, as ``Coordinator.save``
    and ``sb3-aen train`` write it: agents of any name), or None for a folder that is not one."""
    try:
        data = json.loads((folder / MANIFEST_NAME).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("format") != TEAM_MANIFEST_FORMAT:
        return None  # an export's manifest.json, or a user's file
    from sb3_aen.export import team_members  # heavy: torch (only once a team folder is found)

    return team_members(folder)


def _zip_of_a_team(run: Path, generic: bool) -> dict[str, Path] | None:
    """``{agent: zip}`` for one agent's zip inside a team checkpoint, named as its manifest names it; refused
    unless ``generic`` when its team has partners (one agent alone is not a controller)."""
    team = _team_checkpoint_members(run.parent)
    owner = next((a for a, z in (team or {}).items() if z.name == run.name), None)
    if owner is None:
        return None
    assert team is not None  # owner is one of its agents
    if len(team) > 1 and not generic:
        raise CliError(
            f"{run} is agent {owner!r} of the team in {run.parent}; export the team folder instead "
            f"(`sb3-aen export {run.parent} --out ...`, which exports {', '.join(team)} together), or pass --fields "
            "generic for a graph of this agent alone that cannot drive a robot")
    return {owner: run}


def _zip_members(run: Path, generic: bool) -> dict[str, Path]:
    """``{name: zip}`` for one zip: its agent's name inside a team, ``"team"`` for a centralized policy."""
    if run.suffix != ".zip":
        raise CliError(f"{run}: not a .zip checkpoint")
    in_team = _zip_of_a_team(run, generic)
    if in_team is not None:
        return in_team
    if run.stem in AGENT_NAMES and not generic:
        # One agent alone is not a controller: its partner's joints would have no name and its
        # partner's arm no command. The team folder exports all agents into one manifest.
        raise CliError(
            f"{run} is one agent of a team run; export the team folder instead "
            f"(`sb3-aen export {run.parent} --out ...`, which exports {' and '.join(a + '.zip' for a in AGENT_NAMES)} "
            "together), or pass --fields generic for a graph that cannot drive a robot")
    name = run.stem if run.stem in AGENT_NAMES else "team"
    return {name: run}


def _find_members(run: Path, generic: bool = False) -> dict[str, Path]:
    if run.is_file():
        return _zip_members(run, generic)
    if not run.is_dir():
        raise CliError(f"{run}: no such file or folder")
    # A team run: one zip per agent, named after the agent (what the coordinator writes), top level or
    # one folder down (``team/``, ``models/left.zip``). A team checkpoint's manifest names its agents and their
    # order; without one, the zips must be left.zip and right.zip (agent order = the order of AGENT_NAMES).
    for folder in (run, *sorted(p for p in run.iterdir() if p.is_dir())):
        members = _team_checkpoint_members(folder)
        if members:
            return members
        team = {a: folder / f"{a}.zip" for a in AGENT_NAMES if (folder / f"{a}.zip").is_file()}
        if team:
            if len(team) != len(AGENT_NAMES):
                missing = sorted(set(AGENT_NAMES) - set(team))
                raise CliError(f"{folder}: team run is missing {', '.join(m + '.zip' for m in missing)}")
            return team
    zips = sorted(run.glob("*.zip")) or sorted(run.glob("*/*.zip"))
    if len(zips) == 1:
        return {"team": zips[0]}
    if not zips:
        raise CliError(f"{run}: no zip checkpoint found (expected a team folder, left.zip/right.zip or a single model "
                       "zip)")
    raise CliError(f"{run}: several checkpoints ({', '.join(z.name for z in zips[:5])}) and no team manifest.json naming "
                   "their agents; save the team with Coordinator.save, or pass one zip to export")


def run_export(args: argparse.Namespace) -> int:
    """Handler of ``sb3-aen export``."""
    try:
        members = _find_members(Path(args.run), generic=args.fields == "generic")
        from sb3_aen.export import export_team  # heavy: torch (see the module docstring)

        vec_normalize = {}
        for name, path in members.items():
            stats = path.parent / "vecnormalize.pkl"  # rl-zoo3's name for VecNormalize statistics
            if stats.is_file():
                vec_normalize[name] = stats
        trained = _trained_env_kwargs(Path(args.run))
        extra: dict[str, Any] = {"run": str(Path(args.run).absolute())}
        if _is_positive(trained.get("delta")):
            extra["delta"] = float(trained["delta"])  # the gap feature's unit on --ur (kinematics.shared_vector)
        force_limit = args.force_limit
        if force_limit is None:
            force_limit = float(trained["force_limit"]) if _is_positive(trained.get("force_limit")) else None
        out = export_team(members, args.out, policy_rate_hz=args.policy_rate, fields=args.fields, overwrite=args.overwrite,
                          vec_normalize=vec_normalize or None, parity_samples=args.parity_samples, extra=extra,
                          force_limit_n=None if force_limit == _OFF else force_limit)
    except (CliError, ManifestError, ValueError, OSError) as exc:
        return _fail(str(exc))
    what = "the centralized policy (one graph for both arms)" if list(members) == ["team"] else ", ".join(members)
    print(f"exported {what} to {out}")
    return 0


# -- deploy ------------------------------------------------------------------------------------------
def add_deploy_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``deploy DIR --sim`` (and ``--ur``) to an argparse subparsers object."""
    p = subparsers.add_parser(
        "deploy",
        help="run an exported policy with the 20 Hz interpolating controller (simulator or UR arms)",
        description="Run an export folder through the standalone controller: every 4 Hz action is spread "
        "over five 20 Hz ticks by linear interpolation, each command passes the safety filter, and a run log "
        "(CSV + plot) is written. --sim replays in the two-arm lift simulator (and, with --compare, also at "
        "zero-order hold for the smoothness comparison); --ur drives real arms through ur_rtde, checking every measured "
        "joint against its limits each tick; with --calibration (each arm's base pose in one world frame) it computes "
        "the gripper-distance margin and the pot height/tilt/gap the shipped teams read from forward kinematics.",
    )
    p.add_argument("export_dir", nargs="?", help="folder written by `sb3-aen export` (omit with --scripted)")
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--sim", action="store_true", help="replay in the simulator (real MuJoCo physics)")
    target.add_argument("--ur", nargs="+", metavar="ARM=IP", help="UR arms, e.g. left=192.168.1.10 right=192.168.1.11")
    p.add_argument("--scripted", action="store_true", help="replay the env's scripted reference lift instead of a policy")
    p.add_argument("--rate", type=float, default=20.0, help="control rate, Hz (default 20; a multiple of the policy rate)")
    p.add_argument("--no-interp", action="store_true", help="zero-order hold instead of linear interpolation")
    p.add_argument("--compare", action="store_true", help="(--sim) also replay with zero-order hold and plot both")
    p.add_argument("--policy-steps", type=int, default=200, help="(--sim) episode length in policy steps (default 200)")
    p.add_argument("--max-velocity", type=float, default=None,
                   help="joint velocity limit, rad/s (default: the manifest's action bound, 0.04 for the shipped teams; "
                        "never above it)")
    p.add_argument("--max-delta", type=float, default=None,
                   help="largest command change per tick, rad/s (default 0.02, or the action bound if lower; never above it)")
    p.add_argument("--delta-mode", choices=("hold", "ramp", "off"), default="hold",
                   help="what a refused command becomes: hold (resend the last; paper), ramp (step toward it), off")
    p.add_argument("--gripper-delta", type=_gripper_delta_arg, default=None, metavar="M|off",
                   help="stop if |d_t - d_0| exceeds this, m (default 0.02; 'off': no gripper margin). On --ur the "
                        "distance comes from forward kinematics and needs --calibration")
    p.add_argument("--force-limit", type=_force_limit_arg, default=None, metavar="N|off",
                   help="stop when a gripper's measured force exceeds this, newtons (default: the manifest's "
                        "force_limit_n, none if it has none; 'off': none). --sim reads the handle contact force; --ur "
                        "reads getActualTCPForce, compensated by a rest reading taken before the first command")
    p.add_argument("--calibration", default=None, metavar="FILE",
                   help="(--ur) JSON file with each arm's base pose in a common world frame (see docs/deployment.md): "
                        "the gripper margin and the pot height/tilt/gap shared features are computed from it")
    p.add_argument("--duration", type=float, default=None, help="(--ur) seconds to run (default: the sim episode length)")
    p.add_argument("--realtime", action="store_true", help="(--sim) pace the loop on the wall clock")
    p.add_argument("--out", default=None, help="folder for run log, plot and summary (default: EXPORT_DIR/deploy_runs, "
                   "which holds the latest deploy); an existing --out is replaced only with --overwrite")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out that holds an earlier deploy's logs")
    p.set_defaults(func=run_deploy)
    return p


DEFAULT_GRIPPER_DELTA = 0.02
_OFF = "off"


def _gripper_delta_arg(text: str) -> float | str:
    if text.strip().lower() in (_OFF, "none"):
        return _OFF
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected metres or 'off', got {text!r}") from None


def _force_limit_arg(text: str) -> float | str:
    if text.strip().lower() in (_OFF, "none"):
        return _OFF
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected newtons or 'off', got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number of newtons > 0 or 'off', got {text!r}")
    return value


def _force_limit(args: argparse.Namespace) -> float | None:
    """``--force-limit``, else the export's ``force_limit_n`` (None: no force limit)."""
    value = getattr(args, "force_limit", None)
    if value is not None:
        return None if value == _OFF else float(value)
    if getattr(args, "export_dir", None):
        from sb3_aen.deploy.manifest import load_manifest

        return load_manifest(args.export_dir, verify=False).force_limit_n  # verified when the policy loads
    return None


def _gripper_delta(args: argparse.Namespace) -> float | None:
    value = getattr(args, "gripper_delta", None)
    if value is None:
        return DEFAULT_GRIPPER_DELTA
    return None if value == _OFF else float(value)


DEFAULT_MAX_VELOCITY = 0.04
DEFAULT_MAX_DELTA = 0.02


def _action_bound(args: argparse.Namespace) -> float | None:
    """The largest action magnitude the export's manifest allows (rad/s); None for --scripted."""
    if not getattr(args, "export_dir", None):
        return None
    from sb3_aen.deploy.manifest import load_manifest

    manifest = load_manifest(args.export_dir, verify=False)  # verified when the policy loads
    return max(float(max(abs(p.action_low).max(), abs(p.action_high).max())) for p in manifest.policies)


def _bounded(args: argparse.Namespace, name: str, default: float, bound: float | None) -> float:
    value = getattr(args, name)
    flag = "--" + name.replace("_", "-")
    # the manifest's bounds are the action space's float32 values (0.04 is 0.03999999911): compare at that precision
    above = bound is not None and (value if value is not None else default) > bound * (1 + 1e-6)
    if value is None:
        return cast(float, bound) if above else default  # above: bound is not None
    if not (math.isfinite(value) and value > 0):
        raise CliError(f"{flag} must be a positive, finite number of rad/s, got {value}")
    if above:
        raise CliError(f"{flag} {value:g} rad/s is above the manifest's action bound {bound:g} rad/s: the controller "
                       "never sends more than the policy was trained to command")
    return float(value)


def _limits(args: argparse.Namespace) -> Any:
    bound = _action_bound(args)
    return SafetyLimits(max_velocity=_bounded(args, "max_velocity", DEFAULT_MAX_VELOCITY, bound),
                        max_delta=_bounded(args, "max_delta", DEFAULT_MAX_DELTA, bound), delta_mode=args.delta_mode,
                        gripper_delta=_gripper_delta(args), force_limit=_force_limit(args))


def _print_table(rows: list[dict[str, Any]]) -> None:
    keys = list(rows[0])
    widths = {k: max(len(k), *(len(str(r[k])) for r in rows)) for k in keys}
    print("  ".join(k.ljust(widths[k]) for k in keys))
    for r in rows:
        print("  ".join(str(r[k]).ljust(widths[k]) for k in keys))


def _check_deploy_args(args: argparse.Namespace) -> None:
    if args.scripted and args.export_dir:
        raise CliError("give either an export folder or --scripted, not both")
    if not args.scripted:
        if not args.export_dir:
            raise CliError("an export folder is required (or --scripted with --sim)")
        if not (Path(args.export_dir) / MANIFEST_NAME).is_file():
            raise CliError(f"{args.export_dir}: not an export folder (no {MANIFEST_NAME}); run `sb3-aen export` first")
    if args.scripted and not args.sim:
        raise CliError("--scripted replays only in the simulator (--sim)")
    if args.policy_steps < 1:
        raise CliError(f"--policy-steps must be positive, got {args.policy_steps}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        # Checked before any arm is connected; inf would otherwise fail only when the tick count is computed.
        raise CliError(f"--duration must be a positive, finite number of seconds, got {args.duration}")
    if getattr(args, "calibration", None) and not args.ur:
        raise CliError("--calibration places real arms' bases; it is for --ur (the simulator knows its own scene)")


def _sim_runs(args: argparse.Namespace, policy: Any, limits: Any) -> list[Any]:
    if policy != "scripted":
        policy = TeamPolicy(policy)  # load once; validates the manifest before the simulator starts
        _check_commands_every_arm(policy, ["left", "right"])
    runs = [replay_in_sim(policy, label="20 Hz interpolated" if not args.no_interp else "zero-order hold",
                          control_rate_hz=args.rate, interpolate=not args.no_interp, limits=limits,
                          policy_steps=args.policy_steps, realtime=args.realtime)]
    if args.compare:
        # The comparison counts, but does not act on, the change limit: with it enforced the hold
        # profile is refused at its first jump and there would be nothing to compare.
        runs.append(replay_in_sim(policy, label="4 Hz hold (no interpolation)", control_rate_hz=args.rate,
                                  interpolate=False, limits=replace(limits, delta_mode="off"),
                                  policy_steps=args.policy_steps, realtime=args.realtime))
    return runs


def _why_failed(run: Any) -> str:
    if run.report.safe_stopped:
        return "safety stop: " + run.report.end_reason
    if run.env_safety_stop:
        return "env safety stop (gripper margin)"
    return f"pot reached only {run.final_pot_height:.3f} m"


def run_deploy(args: argparse.Namespace) -> int:
    """Handler of ``sb3-aen deploy``."""
    try:
        _check_deploy_args(args)
        limits = _limits(args)
        default_out = Path(args.export_dir) / "deploy_runs" if args.export_dir else Path("deploy_runs")
        output = DeployOutput(Path(args.out) if args.out else default_out, args.overwrite, is_default=not args.out)
    except (CliError, ManifestError, ValueError, ImportError) as exc:
        return _fail(str(exc))
    try:
        policy: Any = "scripted" if args.scripted else args.export_dir
        if args.ur:
            return _deploy_ur(args, policy, limits, output)
        runs = _sim_runs(args, policy, limits)
    except (CliError, ManifestError, ValueError, ImportError) as exc:
        output.discard()
        return _fail(str(exc))
    except BaseException:
        output.discard()
        raise
    out = output.path
    for i, run in enumerate(runs):
        run.log.write_csv(out / f"run{i}_{'interp' if run.label.startswith('20') else 'hold'}.csv")
    plot = plot_runs({r.label: r.log for r in runs}, out / "command_profile.png",
                     title="commanded joint velocity: interpolated vs hold" if len(runs) > 1 else "")
    plot_runs({r.label: r.log for r in runs}, out / "command_profile_start.png", title="first 2 s", window=(0.0, 2.0))
    rows = [r.row() for r in runs]
    (out / "summary.json").write_text(json.dumps({"runs": rows, "timing_s": runs[0].report.timing_table()}, indent=2))
    out = output.commit()
    _print_table(rows)
    print(f"run logs, {plot.name} (and _start.png, the first 2 s) and summary.json in {out}")
    if not runs[0].success:
        print(f"replay failed: {_why_failed(runs[0])}", file=sys.stderr)
        return 1
    return 0


def _parse_hosts(items: list[str]) -> dict[str, str]:
    hosts: dict[str, str] = {}
    for item in items:
        arm, sep, ip = item.partition("=")
        arm, ip = arm.strip(), ip.strip()
        if not sep or not arm or not ip:
            raise CliError(f"--ur takes ARM=IP pairs, got {item!r}")
        if arm in hosts:
            raise CliError(f"--ur names arm '{arm}' twice")
        hosts[arm] = ip
    by_ip: dict[str, list[str]] = {}
    for arm, ip in hosts.items():
        by_ip.setdefault(robots.host_key(ip), []).append(arm)
    for ip, arms in by_ip.items():
        if len(arms) > 1:
            raise CliError(f"--ur gives arms {' and '.join(arms)} the same IP {ip}: every arm has its own controller, "
                           "give each its own address (e.g. left=192.168.1.10 right=192.168.1.11)")
    return hosts


def _ur_backend_kwargs(args: argparse.Namespace, policy: Any, hosts: dict[str, str]) -> dict[str, Any]:
    """What the UR backend needs beyond the hosts: the calibration and the shared features the policy reads."""
    calibration = load_calibration(args.calibration) if args.calibration else None
    names: tuple[str, ...] = ()
    kw = sim_env_kwargs_for(policy)
    if kw is not None:
        names = tuple(kw["shared_features"].split(","))
    if calibration is None:
        if names:
            raise CliError(f"{args.export_dir}: the policy reads the shared features {','.join(names)} (pot height, "
                           "tilt, ...), which a UR arm does not measure; give --calibration FILE (each arm's base pose "
                           "in one world frame) so they are estimated from the arms' forward kinematics")
        if _gripper_delta(args) is not None:
            raise CliError(f"--gripper-delta {_gripper_delta(args)} m needs the gripper distance, which on --ur comes from "
                           "forward kinematics of both arms and the bases' placement: give --calibration FILE "
                           "(docs/deployment.md), or --gripper-delta off to run without the gripper margin")
        return {}
    missing = sorted(set(hosts) - set(calibration.arms))
    if missing or len(hosts) != 2:
        raise CliError(f"{args.calibration}: the calibration must place both arms {sorted(hosts)} "
                       f"(it has {sorted(calibration.arms)})")
    delta = policy.manifest.extra.get("delta", DEFAULT_GAP_DELTA)
    if not (isinstance(delta, (int, float)) and not isinstance(delta, bool) and math.isfinite(delta) and delta > 0):
        delta = DEFAULT_GAP_DELTA
    return {"calibration": calibration, "shared_features": names, "gap_delta": float(delta)}


def _check_commands_every_arm(policy: TeamPolicy, arms: list[str]) -> None:
    # What the policies command (the layout's slots), not the manifest's `arms` list: an arm listed there that no
    # policy drives would be held still as surely as an arm missing from it.
    commanded = sorted({arm for arm, _joint in policy.layout.slots})
    idle = sorted(set(arms) - set(commanded))
    if idle:
        raise CliError(f"{policy.folder}: the export commands {commanded} but the cell has {sorted(arms)}: "
                       f"{', '.join(idle)} would be held still while its partner moves the shared part; export the whole "
                       "team (`sb3-aen export RUN`)")


def _deploy_ur(args: argparse.Namespace, policy: Any, limits: Any, output: DeployOutput) -> int:
    hosts = _parse_hosts(args.ur)
    policy = TeamPolicy(policy)  # validated, and its shared features known, before any arm is connected
    _check_commands_every_arm(policy, list(hosts))
    tick_ratio(policy.policy_rate_hz, args.rate)  # a --rate that is no multiple of the policy's: refused unconnected
    kwargs = _ur_backend_kwargs(args, policy, hosts)
    if limits.force_limit is not None:
        kwargs["force_sensing"] = True  # the rest reading is taken on connecting, before the first command
    try:
        backend = robots.URBackend(hosts, **kwargs)
    except ForceCalibrationError as exc:
        raise CliError(f"force calibration failed, nothing was commanded: {exc}") from None
    except (RuntimeError, OSError) as exc:  # ur_rtde raises RuntimeError when it cannot connect
        raise CliError(f"could not connect to the UR arms {hosts}: {exc}") from None
    with backend:
        loop, log = build_controller(policy, backend, control_rate_hz=args.rate, interpolate=not args.no_interp,
                                     limits=limits)
        seconds = args.duration if args.duration is not None else args.policy_steps / loop.interpolator.policy_rate_hz
        try:
            report = loop.run(max_ticks=round(seconds * args.rate))
        finally:
            log.write_csv(output.path / "ur_run.csv")
            if sys.exc_info()[0] is not None:  # the run raised: keep its log where the user looks for it
                output.commit()
    (output.path / "summary.json").write_text(json.dumps(report.summary(), indent=2))
    output.commit()
    print(json.dumps(report.summary(), indent=2))
    if report.safe_stopped:
        print(f"safe stop: {report.end_reason}", file=sys.stderr)
    return 1 if report.safe_stopped else 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point: ``python -m sb3_aen.deploy.cli {export,deploy} ...``."""
    parser = argparse.ArgumentParser(prog="sb3-aen")
    sub = parser.add_subparsers(dest="command", required=True)
    add_export_parser(sub)
    add_deploy_parser(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
