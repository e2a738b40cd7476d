"""Many closed-loop simulations across worker processes.

One simulation is a pure function of (map, path, controller, model parameters): `simulate_task`
turns those into one record with the fields `SIM_FIELDS`. Each worker compiles a scene once per
(map, friction) and reuses it; `simulate` places the robot at each path's start pose in a fresh
`MjData`, so a record does not depend on which worker ran it or what it ran before.

Model parameters are overrides of the drive-train, drive-loop, friction and controller dataclasses
(`energy.DriveTrain`, `drive.DriveLoop`, `energy.Friction`, `control.Gains`), given as a mapping
``{"drive_train": {...}, "drive_loop": {...}, "friction": {...}, "controller": {...}}`` of field
values; a group that is absent keeps its defaults (the controller's: the dissertation's gains). A path whose plan failed is not driven: its record is a failure
``"plan failed: <reason>"``. An exception inside a run is caught and recorded (``crashed`` True,
``failure "crash: <type>: <message>"``), so one bad run does not stop the others.

`simulate_paths` runs a list of paths in this process or a process pool and returns the records in
input order. `qlmujoco.runs` builds on `simulate_task` for resumable studies and the Ray backend.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from typing import Mapping, Sequence

import numpy as np

from .control import VectorFieldController, WaypointController
from .grid import GridMap
from .path import Path
from .store import check_jobs, pool_map

CONTROLLERS = {"vector_field": VectorFieldController, "waypoint": WaypointController}
SIM_FIELDS = ("success", "failure", "crashed", "time_s", "distance_m", "effort_rad", "mechanical_energy_j",
              "motor_energy_j", "battery_energy_j", "mean_power_w", "tracking_rms_m", "tracking_max_m", "contacts")
"""Fields of a simulation record; units in the names (s, m, rad, J, W). `crashed` marks a run that
raised an exception (its reason in `failure`)."""
METRIC_FIELDS = SIM_FIELDS[3:]
PARAM_GROUPS = ("drive_train", "drive_loop", "friction", "controller")
"""Model-parameter groups: keyword arguments of `simulate` (drive_train, drive_loop), of
`scene.compile_scene` (friction) and the controller's gains (`control.Gains`)."""

_scenes: dict = {}


def _param_classes() -> dict:
    from .control import Gains
    from .drive import DriveLoop
    from .energy import DriveTrain, Friction

    return {"drive_train": DriveTrain, "drive_loop": DriveLoop, "friction": Friction, "controller": Gains}


def resolve_params(overrides: Mapping[str, Mapping[str, float]] | None = None) -> dict[str, dict]:
    """Every model parameter's value: the dataclass defaults with ``overrides`` applied.

    Raises:
        ValueError: an unknown group or field (the message names it).
    """
    overrides = dict(overrides or {})
    unknown = set(overrides) - set(PARAM_GROUPS)
    if unknown:
        raise ValueError(f"unknown model-parameter group(s) {sorted(unknown)}; choose from {list(PARAM_GROUPS)}")
    out = {}
    for group, cls in _param_classes().items():
        fields = cls.__dataclass_fields__
        bad = set(overrides.get(group, {})) - set(fields)
        if bad:
            raise ValueError(f"unknown {cls.__name__} field(s) {sorted(bad)}; choose from {sorted(fields)}")
        out[group] = asdict(cls(**overrides.get(group, {})))
    return out


def failure_record(failure: str, crashed: bool = False) -> dict:
    """A record of a run that did not finish: metrics NaN."""
    return {"success": False, "failure": failure, "crashed": crashed, **{k: math.nan for k in METRIC_FIELDS[:-1]},
            "contacts": 0}


def _scene(grid_map: GridMap, friction: dict | None):
    from .scene import compile_scene

    key = (grid_map.content_hash, json.dumps(friction, sort_keys=True))
    if key not in _scenes:
        if len(_scenes) > 8:
            _scenes.clear()
        kwargs = {} if friction is None else {"friction": _param_classes()["friction"](**friction)}
        _scenes[key] = compile_scene(grid_map, **kwargs)
    return _scenes[key]


def _simulate(grid_map: GridMap, path: Path, controller: str, params: Mapping[str, Mapping] | None) -> dict:
    from .simulate import simulate

    params = params or {}
    classes = _param_classes() if params else {}
    sim_kwargs = {g: classes[g](**params[g]) for g in ("drive_train", "drive_loop") if g in params}
    model = _scene(grid_map, params.get("friction"))
    gains = classes["controller"](**params["controller"]) if "controller" in params else None
    follower = CONTROLLERS[controller]() if gains is None else gains.controller(controller)
    res = simulate(grid_map, path, follower, model=model, **sim_kwargs)
    return {
        "success": bool(res.success),
        "failure": res.failure or "",
        "crashed": False,
        "time_s": round(res.time, 9),  # MuJoCo sums its steps: 246.79999999992052 is 246.8 s
        "distance_m": res.distance,
        "effort_rad": res.effort,
        "mechanical_energy_j": res.mechanical_energy,
        "motor_energy_j": res.motor_energy,
        "battery_energy_j": res.battery_energy,
        "mean_power_w": res.mean_power,
        "tracking_rms_m": res.tracking_rms,
        "tracking_max_m": res.tracking_max,
        "contacts": res.contacts,
        **_parts(res, follower),
    }


PART_FIELDS = ("electronics_energy_j", "cruise_energy_j", "ramp_energy_j", "in_place_energy_j", "corner_energy_j",
               "turn_energy_j", "cruise_time_s", "ramp_time_s", "in_place_time_s", "corner_time_s",
               "rim_speed_sq_m2_s")
"""Optional fields of a simulation record: its battery energy and time split by what the robot
did (`energy.motion_parts`; electronics + cruise + ramp + turn = battery energy), and
``rim_speed_sq_m2_s``, the integral over the run of the mean of the two wheels' squared rim speeds
(m^2/s: a drag of c v^2 W per wheel pair costs c times it, J). Not among `SIM_FIELDS` (records
stored before them stay valid); NaN for a run without them."""


def _parts(res, follower) -> dict:
    """`PART_FIELDS` of a `SimResult` (NaN where it has no per-period motor energy)."""
    from .energy import motion_parts

    if res.period_motor_energy is None:
        return dict.fromkeys(PART_FIELDS, math.nan)
    parts = motion_parts(res.t, res.v, res.omega, res.period_motor_energy, float(getattr(follower, "speed", 0.12)),
                         0.0)
    parts["electronics_energy_j"] = res.battery_energy - res.motor_energy
    radius = float(getattr(getattr(follower, "robot", None), "wheel_radius", 0.0975))
    rim = 0.5 * ((radius * res.left) ** 2 + (radius * res.right) ** 2)
    parts["rim_speed_sq_m2_s"] = float(np.sum(0.5 * (rim[1:] + rim[:-1]) * np.diff(res.t))) if len(rim) > 1 else 0.0
    return {k: parts[k] for k in PART_FIELDS}


def simulate_task(task: tuple[GridMap, Path, str, Mapping | None]) -> dict:
    """One record (`SIM_FIELDS`) for ``(grid_map, path, controller, params)``; never raises for a
    failure inside the run (it is recorded)."""
    grid_map, path, controller, params = task
    if not path.success:
        return failure_record(f"plan failed: {path.failure}")
    try:
        return _simulate(grid_map, path, controller, params)
    except Exception as exc:  # noqa: BLE001 - a crashed run is recorded and the others go on
        return failure_record(f"crash: {type(exc).__name__}: {exc}", crashed=True)


def check_controller(controller: str) -> None:
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; choose from {sorted(CONTROLLERS)}")


def process_map(tasks: Sequence, jobs: int | None, progress=None):
    """Yield ``(index, simulate_task(tasks[index]))`` as runs finish, on ``jobs`` worker processes
    (1: in this process)."""
    for i, rec in pool_map(simulate_task, tasks, jobs):
        yield i, rec
        if progress:
            progress()


def simulate_paths(grid_map: GridMap, paths: Sequence[Path], controller: str = "vector_field",
                   jobs: int | None = None, progress=None, params: Mapping | None = None) -> list[dict]:
    """Simulate every path with a fresh ``controller`` (``"vector_field"`` or ``"waypoint"``).

    Args:
        jobs: worker processes; None uses every core. 1 runs in this process.
        progress: optional callable, called once per finished path.
        params: model-parameter overrides (see the module docstring); None keeps the defaults.

    Returns:
        One record per path, in order, with the fields `SIM_FIELDS` (units in the names).
    """
    check_controller(controller)
    check_jobs(jobs)
    tasks = [(grid_map, p, controller, params) for p in paths]
    out: list = [None] * len(tasks)
    for i, rec in process_map(tasks, jobs, progress):
        out[i] = rec
    return out
