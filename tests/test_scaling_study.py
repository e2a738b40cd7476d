"""The scaling study: its fits on synthetic data with known exponents, where it says QL breaks,
and a tiny run end to end (summary fields, resume)."""

import json
import math

import numpy as np
import pytest

from qlmujoco.fits import fit_exponential, fit_power_law
from qlmujoco.studies.scaling_study import RECORD_FIELDS, breaking_point, fit_sweeps, main


def test_power_law_and_exponential_fits_recover_known_growth():
    """y = 3 x^1.7 exactly, then with 5 % noise: the exponent's 95 % interval holds 1.7. A fit on
    the wrong axis (x instead of log x) or an interval from the wrong t quantile fails."""
    x = np.array([10, 20, 40, 80, 160, 320.0])
    exact = fit_power_law(x, 3 * x ** 1.7)
    assert exact["exponent"]["value"] == pytest.approx(1.7) and exact["factor"] == pytest.approx(3)
    rng = np.random.default_rng(1)
    noisy = fit_power_law(x, 3 * x ** 1.7 * np.exp(rng.normal(0, 0.05, x.size)))
    assert noisy["exponent"]["low"] < 1.7 < noisy["exponent"]["high"]
    assert noisy["exponent"]["high"] - noisy["exponent"]["low"] < 0.2
    k = np.arange(1, 9)
    growth = fit_exponential(k, 5 * 2.0 ** k)
    assert growth["per_unit"]["value"] == pytest.approx(2.0) and growth["factor"] == pytest.approx(5)
    # Points that cannot be logged are left out and counted.
    assert fit_power_law([1, 2, 3, 0], [1, 4, 9, 5])["n"] == 3


def synthetic(sweep, x_name, xs, exponent, converged=lambda x: True):
    out = []
    for x in xs:
        for seed in (0, 1):
            cells = x if x_name == "cells" else 400
            targets = x if x_name == "targets" else 4
            episodes = 7.0 * x ** exponent * (1.02 if seed else 0.98)
            out.append({"sweep": sweep, "rows": int(math.sqrt(cells)), "cols": int(math.sqrt(cells)), "cells": cells,
                        "targets": targets, "seed": seed, "states": cells * 4 * 2 ** targets, "mdp_bytes": None,
                        "episodes": episodes, "steps": episodes * 30, "train_seconds": episodes * 1e-5,
                        "check_seconds": 0.0, "exact_seconds": 1e-6 * cells, "converged": converged(x)})
    return out


def test_fit_sweeps_gives_the_exponents_the_data_were_made_with_and_leaves_out_unconverged_runs():
    recs = synthetic("size", "cells", [100, 400, 1600, 6400], 1.3, converged=lambda x: x < 6400)
    recs += synthetic("targets", "targets", [1, 2, 3, 4], 2.0)
    fits = fit_sweeps(recs)
    size = fits["size"]["fits"]
    assert size["states"]["power_law"]["exponent"]["value"] == pytest.approx(1.0)
    assert size["episodes"]["power_law"]["exponent"]["low"] < 1.3 < size["episodes"]["power_law"]["exponent"]["high"]
    assert size["episodes"]["power_law"]["n"] == 6  # the two runs out of budget are not in the fit
    assert fits["targets"]["fits"]["states"]["exponential"]["per_unit"]["value"] == pytest.approx(2.0)
    bp = breaking_point(recs)
    assert bp["size"]["largest_all_converged"] == 1600 and bp["size"]["first_not_converged"] == 6400
    assert bp["targets"]["first_not_converged"] is None


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("scaling")
    args = ["--sizes", "6", "8", "--targets", "1", "2", "--many", "3", "17", "--target-map", "8", "--seeds", "1",
            "--max-episodes", "20000", "--greedy-starts", "3", "--tour-starts", "2", "--routing-solutions", "5",
            "--jobs", "1", "--out", str(out)]
    return out, args, main(args)


def test_a_tiny_run_writes_every_record_field_and_the_answer(tiny_run):
    out, _, summary = tiny_run
    on_disk = json.loads((out / "summary.json").read_text())
    assert {"records", "fits", "answer", "meta", "breaking_point"} <= set(on_disk)
    recs = on_disk["records"]
    assert len(recs) == 6
    for r in recs:
        assert set(RECORD_FIELDS) <= set(r)
    ql = [r for r in recs if r["sweep"] != "many"]
    assert all(r["states"] == r["rows"] * r["cols"] * 4 * 2 ** r["targets"] for r in recs)
    assert all(r["converged"] and r["success_rate"] == 1.0 and r["gap_pct"] >= 0 for r in ql)
    assert all(r["tour_gap_pct"] == pytest.approx(0, abs=1e-9) for r in ql)  # the tour planner is exact
    many17 = next(r for r in recs if r["targets"] == 17)
    assert many17["ql_left_out"] and many17["tour_plan_ms"] is None  # past the exact programme
    assert "In short" in summary["answer"]
    for name in ("scaling_size.png", "scaling_targets.png", "many_targets.png", "instances.csv"):
        assert (out / name).is_file()


def test_resume_takes_every_stored_instance(tiny_run, capsys):
    out, args, summary = tiny_run
    lines = (out / "instances.jsonl").read_text().splitlines()
    again = main(args + ["--resume"])
    assert "6 instances on disk" in capsys.readouterr().err
    assert (out / "instances.jsonl").read_text().splitlines() == lines
    assert again["records"] == summary["records"]


def test_bad_options_are_one_line_errors():
    with pytest.raises(SystemExit) as err:
        main(["--sizes", "2"])
    assert err.value.code == 2


def test_the_report_gives_the_study_its_own_section(tiny_run, tmp_path):
    import shutil

    from qlmujoco.studies.report import build_report

    out, _, summary = tiny_run
    shutil.copytree(out, tmp_path / "scaling_study")
    text = build_report(tmp_path)
    assert "## How far tabular QL scales (run `scaling_study/`)" in text
    assert "Energy study" not in text and summary["answer"].splitlines()[0] in text
