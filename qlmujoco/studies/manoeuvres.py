"""What one manoeuvre costs the simulated Pioneer 3-DX: a cell of straight driving, a 90-degree turn in
place, a 180-degree reversal, and a 90-degree corner, with each controller. Prints a table.

Each cost is a difference of two runs on an open 5 x 16 grid that differ only by that manoeuvre,
so starting, stopping and the approach to the last waypoint cancel:

* cell (0.5 m): ``k + 1`` cells straight minus ``k`` cells straight;
* turn in place, 90 / 180 degrees: turn at the start, then ``k`` cells, minus the same ``k`` cells
  started facing the right way;
* corner, 90 degrees: ``k`` cells, a left turn, ``k`` cells, minus ``2 k`` cells straight (the
  vector field rounds it, the waypoint controller turns almost on the spot);
* reversal mid-path: ``k`` cells out and ``k`` back minus ``2 k`` cells straight.

Every run uses the default scene, friction, drive train and drive loop (`simulate`'s defaults).
The last two columns are the battery and the motor energy in cells of straight driving: the turn /
cell ratio a reward for this robot should use (battery: what it costs; motor: what it would cost if
the electronics drew nothing).

``--sensitivity`` repeats the cell, the turn in place and the corner with each assumed parameter
(electronics draw, armature resistance, tyre scrub, rolling resistance, caster scrub, the
gearmotors' fitted no-load drag, the firmware's angular acceleration limits, the controllers'
in-place turn rate) halved and doubled, and with the tyre scrub charged only while turning in
place, and prints the turn / cell ratios.

Run: ``python -m experiments.manoeuvres [--cells 4] [--sensitivity]``.
"""

from __future__ import annotations


from dataclasses import replace

from . import commands
from qlmujoco.cli import OneLineParser
from qlmujoco import Pose, parse_map, path_from_actions
from qlmujoco.control import Gains
from qlmujoco.drive import PIONEER_DRIVE_LOOP, DriveLoop
from qlmujoco.energy import PIONEER_DRIVE_TRAIN, PIONEER_FRICTION, DriveTrain, Friction
from qlmujoco.scene import compile_scene
from qlmujoco.simulate import simulate

ROWS, COLS = 5, 16
CONTROLLERS = ("vector_field", "waypoint")
METRICS = ("time", "effort", "mechanical_energy", "motor_energy", "battery_energy")


def _grid(target):
    rows = [["."] * COLS for _ in range(ROWS)]
    rows[target[0]][target[1]] = "1"
    return parse_map("\n".join("".join(r) for r in rows) + "\n", name=f"open_{target[0]}_{target[1]}")


def run(start: Pose, actions, controller, model, drive_train: DriveTrain = PIONEER_DRIVE_TRAIN,
        drive_loop: DriveLoop = PIONEER_DRIVE_LOOP, gains: Gains = Gains()) -> dict:
    """Metrics of one run from ``start``; the map's target is put where the actions end."""
    probe = path_from_actions(_grid((0, 0)), start, actions)
    end = tuple(int(v) for v in probe.poses[-1, :2])
    grid = _grid(end)
    path = path_from_actions(grid, start, actions)
    r = simulate(grid, path, gains.controller(controller), model=model, drive_train=drive_train, drive_loop=drive_loop)
    if not r.success:
        raise RuntimeError(f"{controller} from {start} {list(actions)}: {r.failure}")
    return {m: getattr(r, m) for m in METRICS}


def manoeuvre_costs(cells: int = 4, friction: Friction = PIONEER_FRICTION,
                    drive_train: DriveTrain = PIONEER_DRIVE_TRAIN, drive_loop: DriveLoop = PIONEER_DRIVE_LOOP,
                    gains: Gains = Gains(), manoeuvres=None) -> dict[str, dict[str, dict[str, float]]]:
    """{controller: {manoeuvre: {metric: cost}}} (s, rad, J); ``manoeuvres`` limits the list."""
    model = compile_scene(_grid((0, 0)), friction=friction)
    k = cells
    east, north = Pose(2, 1, 1), Pose(2, 1, 0)  # heading 1: +y, along the 16-column rows
    plans = {
        "cell (0.5 m)": ((east, [0] * (k + 1)), (east, [0] * k)),
        "90-degree turn in place": ((north, [1] + [0] * k), (east, [0] * k)),
        "180-degree turn in place": ((Pose(2, 1, 3), [1, 1] + [0] * k), (east, [0] * k)),
        "90-degree corner": ((Pose(0, 1, 1), [0] * k + [2] + [0] * k), (east, [0] * (2 * k))),
        "reversal mid-path": ((east, [0] * k + [1, 1] + [0] * k), (east, [0] * (2 * k))),
    }
    if manoeuvres is not None:
        plans = {m: plans[m] for m in manoeuvres}
    out = {}
    for name in CONTROLLERS:
        cache: dict = {}

        def cost(start, actions):
            key = (start, tuple(actions))
            if key not in cache:
                cache[key] = run(start, actions, name, model, drive_train, drive_loop, gains)
            return cache[key]

        runs = {m: (cost(*with_it), cost(*without)) for m, (with_it, without) in plans.items()}
        out[name] = {m: {key: a[key] - b[key] for key in METRICS} for m, (a, b) in runs.items()}
    return out


SENSITIVITY = (
    ("electronics_power", "drive_train"), ("armature_resistance", "drive_train"),
    ("no_load_current", "drive_train"), ("tyre_torsional", "friction"), ("rolling_resistance", "friction"),
    ("caster_torsional", "friction"), ("angular_accel", "drive_loop"), ("turn_rate", "gains"),
)
"""The parameters the turn / cell ratios rest on, halved and doubled by ``--sensitivity``: the
assumed ones, the fitted drag (``no_load_current``), the firmware's rotational acceleration
limits (``angular_accel`` and ``angular_decel`` together) and the controllers' in-place turn
rate (``turn_rate``: None is speed / lookahead, 1.2 rad/s)."""


def _varied(name: str, where: str, factor: float) -> dict:
    """The keyword arguments of `manoeuvre_costs` with parameter ``name`` times ``factor``."""
    if where == "friction":
        return {"friction": replace(PIONEER_FRICTION, **{name: getattr(PIONEER_FRICTION, name) * factor})}
    if where == "drive_train":
        return {"drive_train": replace(PIONEER_DRIVE_TRAIN, **{name: getattr(PIONEER_DRIVE_TRAIN, name) * factor})}
    if where == "drive_loop":
        loop = PIONEER_DRIVE_LOOP
        return {"drive_loop": replace(loop, angular_accel=loop.angular_accel * factor,
                                      angular_decel=loop.angular_decel * factor)}
    base = Gains()
    return {"gains": replace(base, turn_rate=factor * base.speed / base.lookahead)}


def sensitivity(cells: int = 4) -> list[tuple[str, float, dict]]:
    """(parameter, factor, costs) for each parameter of `SENSITIVITY` at half and twice its value,
    and ("arc_scrub", 0, costs) with the tyre scrub charged only while turning in place."""
    out = []
    wanted = ("cell (0.5 m)", "90-degree turn in place", "90-degree corner")
    for name, where in SENSITIVITY:
        for factor in (0.5, 2.0):
            out.append((name, factor, manoeuvre_costs(cells, manoeuvres=wanted, **_varied(name, where, factor))))
    out.append(("arc_scrub", 0.0, manoeuvre_costs(cells, manoeuvres=wanted, friction=Friction(arc_scrub=0.0))))
    return out


def main(argv=None) -> None:
    ap = OneLineParser(prog=commands.prog("manoeuvres"), description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=4, help="straight cells around each manoeuvre (default 4)")
    ap.add_argument("--sensitivity", action="store_true",
                    help="also give the turn / cell ratios with each assumed parameter halved and doubled")
    args = ap.parse_args(argv)
    costs = manoeuvre_costs(args.cells)
    print("| controller | manoeuvre | time (s) | effort (rad) | mechanical (J) | motor (J) | battery (J) | "
          "battery in cells | motor in cells |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, table in costs.items():
        cell = table["cell (0.5 m)"]
        for m, c in table.items():
            print(f"| {name} | {m} | {c['time']:.2f} | {c['effort']:.2f} | {c['mechanical_energy']:.2f} | "
                  f"{c['motor_energy']:.2f} | {c['battery_energy']:.1f} | "
                  f"{c['battery_energy'] / cell['battery_energy']:.2f} | {c['motor_energy'] / cell['motor_energy']:.2f} |")

    if args.sensitivity:
        print()
        print("| parameter | x | controller | turn in place / cell, battery | motor | corner / cell, battery | motor |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for name, factor, table in sensitivity(args.cells):
            for ctl, t in table.items():
                cell, turn, corner = t["cell (0.5 m)"], t["90-degree turn in place"], t["90-degree corner"]
                ratio = {m: {k: c[k] / cell[k] for k in ("battery_energy", "motor_energy")} for m, c in
                         (("turn", turn), ("corner", corner))}
                print(f"| {name} | {factor:g} | {ctl} | {ratio['turn']['battery_energy']:.2f} | "
                      f"{ratio['turn']['motor_energy']:.2f} | {ratio['corner']['battery_energy']:.2f} | "
                      f"{ratio['corner']['motor_energy']:.2f} |")


if __name__ == "__main__":
    main()
