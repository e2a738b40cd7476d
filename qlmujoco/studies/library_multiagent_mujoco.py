"""The fleet study's MuJoCo side (``--video``, ``--simulate``): a 3-robot video of ours and a
seeded sample of our grid runs driven physically (`library_multiagent`, `qlmujoco.fleet.sim`)."""

from __future__ import annotations

import json

import numpy as np

from qlmujoco.cli import RunFiles, say
from qlmujoco.files import write_text
from qlmujoco.fleet import allocation, executor, lifts, table, tasks, train

from .library_multiagent_jobs import train_config


def _ours_table(args, seed: int):
    path = args.out / "tables" / f"seed_{seed:02d}.npz"
    try:
        return table.load_fleet_q(path, args.library_map)[0]
    except ValueError:
        say(f"{path}: not there or not readable; training the table again for MuJoCo")
        return train.train_curriculum(args.library_map, train_config(args), seed).q


def mujoco_outputs(args, files: RunFiles) -> None:
    try:
        from qlmujoco.fleet import sim
    except ImportError as exc:
        raise SystemExit(f"--video / --simulate need qlmujoco.fleet.sim, the MuJoCo side ({exc})") from None
    library, seed = args.library_map, args.seeds[0]
    q = _ours_table(args, seed)

    logs = {}  # id of a run with lifts as resources -> its lift log (the video's caption)

    def policy(task):
        if getattr(args, "lift_times", None) is None:
            return executor.run_policy(library, q, task, handover=args.handover)
        out = lifts.run_policy_lifts(library, q, task, args.lift_times, handover=args.handover)
        logs[id(out.run)] = out.lift_log
        return out.run

    def runs_of(n, k=None):
        return [policy(allocation.allocate(library, t, args.allocation))
                for t in tasks.evaluation_tasks(library, n, k or args.runs, args.books, seed, eval_seed=args.eval_seed,
                                                bay_order=args.bay_order)]

    if args.video is not None:
        runs = runs_of(3, 5)
        run = next((r for r in runs if r.success), runs[0])
        info = sim.render_fleet_video(library, run, args.video, lift_log=logs.get(id(run)))
        print(f"video: {args.video} ({info.get('frames', '?')} frames, {info.get('time_s', float('nan')):.1f} s simulated,"
              f" {info.get('robot_contacts', '?')} robot-robot contacts)")
    if args.simulate:
        rows = []
        for n in args.robots:
            runs = runs_of(n)
            rng = np.random.default_rng([seed, n, 2])
            finished = [i for i, r in enumerate(runs) if r.success]  # a grid run that failed has nothing to drive to its end
            pick = sorted(rng.choice(finished, size=min(args.sim_runs, len(finished)), replace=False)) if finished else []
            for k in pick:
                res = sim.simulate_fleet(library, runs[int(k)])
                res.pop("trajectory", None)
                rows.append({"robots": n, "run": int(k), **res})
        files.add(write_text(args.out / "simulate.json", json.dumps(rows, indent=1, allow_nan=True) + "\n"))
        print(f"{'robots':>6} {'runs':>4} {'physical success':>16} {'time (s)':>9} {'energy (J)':>10} {'robot contacts':>14}")
        for n in args.robots:
            rs = [r for r in rows if r["robots"] == n]
            if not rs:
                continue
            energy_key = "battery_energy_j" if "battery_energy_j" in rs[0] else "mechanical_energy_j"
            ok = [r for r in rs if r["success"]]  # time and energy: means over the physically successful runs
            energy = float(np.mean([np.sum(r[energy_key]) for r in ok])) if ok else float("nan")
            time_s = float(np.mean([r["time_s"] for r in ok])) if ok else float("nan")
            print(f"{n:6d} {len(rs):4d} {np.mean([r['success'] for r in rs]):15.0%} {time_s:9.1f}"
                  f" {energy:10.1f} {np.mean([r['robot_contacts'] for r in rs]):14.1f}   ({energy_key}, fleet total;"
                  f" time and energy over {len(ok)} successful runs)")
