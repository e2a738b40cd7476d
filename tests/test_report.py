"""The report's loading and sections: one section per run folder, named after it and saying which
run made it; every malformed summary or timings.json skipped with one line naming the file; a
results folder it cannot write refused; a new kind of summary added as one function."""

import json
import os
import shutil

import pytest

from qlmujoco.studies import report, report_kinds


def grid_summary(map_name="lars_map1", length=14.19):
    """A hand-made grid-study summary: the fields the Table block reads, one Dijkstra row."""
    return {"meta": {"map": map_name, "schedule": "lars2023", "seeds": [0], "start_poses": 4,
                     "training_time_s": {"mean": 1.0}},
            "planners": [{"planner": "dijkstra", "success_rate": 1.0, "path_length_m": length - 0.5,
                          "path_length_m_sd": 1.14, "forward_moves": 2 * (length - 0.5), "turns": 10.0,
                          "turns_sd": 1.9, "turns_after_first_move": 9.65, "turns_after_first_move_sd": 1.88,
                          "planning_time_ms": 0.1, "planning_time_ms_sd": 0.01}]}


def write_run(results, name, summary, command=None, complete=True):
    folder = results / name
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(summary if isinstance(summary, str) else json.dumps(summary))
    if command:
        (folder / "manifest.json").write_text(json.dumps(
            {"command": command, "started": "2025-01-02T03:04:05", "complete": complete, "files": ["summary.json"]}))
    return folder


def build(results, capsys):
    report.main(["--results", str(results)])
    captured = capsys.readouterr()
    return (results / "REPORT.md").read_text(), captured.err.strip().splitlines()


@pytest.fixture(scope="module")
def energy_run(tmp_path_factory):
    """A real energy-study run, as small as it goes (one planner, two starts, no robustness or sweep)."""
    from qlmujoco.studies import energy_study

    root = tmp_path_factory.mktemp("energy_report")
    (root / "tiny.txt").write_text("name: tiny_energy\n1....\n.##..\n....2\n")
    out = root / "results" / "energy_study"
    energy_study.main(["--maps", str(root / "tiny.txt"), "--planners", "bfs", "--starts", "2", "--robust-starts", "0",
                       "--sweep-starts", "0", "--controllers", "vector_field", "--jobs", "1", "--out", str(out)])
    return out


def test_a_scratch_energy_run_is_a_section_of_its_own_named_after_its_folder(tmp_path, energy_run, capsys):
    results = tmp_path / "results"
    shutil.copytree(energy_run, results / "energy_study")
    scratch = shutil.copytree(energy_run, results / "scratch")
    manifest = json.loads((scratch / "manifest.json").read_text())
    manifest["command"] = ["/x/qlmujoco/__main__.py", "energy_study", "--starts", "2", "--out", "results/scratch"]
    manifest["complete"] = False
    (scratch / "manifest.json").write_text(json.dumps(manifest))
    text, err = build(results, capsys)
    assert err == []
    assert text.count("## Energy study (run `") == 2
    assert "## Energy study (run `energy_study/`)" in text and "## Energy study (run `scratch/`)" in text
    # each says which run made it: the command and start time from its manifest
    scratch_part = text[text.index("## Energy study (run `scratch/`)"):]
    assert "made by `qlmujoco energy_study --starts 2 --out results/scratch`" in scratch_part
    assert "not complete (interrupted or still running)" in scratch_part
    first = text[text.index("## Energy study (run `energy_study/`)"):text.index("## Energy study (run `scratch/`)")]
    started = json.loads((energy_run / "manifest.json").read_text())["started"]
    assert f"started {started}, complete." in first


def test_two_grid_runs_of_one_map_are_two_tables_each_with_its_run(tmp_path, capsys):
    results = tmp_path / "results"
    write_run(results, "lars_map1", grid_summary(), ["/x/experiments/lars_map1.py", "--seeds", "20"])
    write_run(results, "try2", grid_summary(length=20.0))  # no manifest
    write_run(results, "mine", grid_summary("my_map"), ["/x/qlmujoco/__main__.py", "grid_study", "--map", "my_map.txt"])
    text, err = build(results, capsys)
    assert err == []
    assert "### Table 2: lars_map1 (run `lars_map1/`)" in text and "### Table 2: lars_map1 (run `try2/`)" in text
    assert "made by `python -m experiments.lars_map1 --seeds 20`" in text
    assert "Run folder `try2/`: no readable manifest.json; `summary.json` written " in text
    # the hand-made Dijkstra row of 14.19 m (cells) reproduces the published one; 20.0 does not
    assert "- Table 2 (lars_map1, run `lars_map1/`): every length and turn count within" in text
    assert "- Table 2 (lars_map1, run `try2/`): outside the published spread: Dijkstra length +5.81." in text
    assert "### Grid study: my_map (run `mine/`)" in text


def _bad_cases():
    def drop(path):
        def edit(summary):
            node = summary
            for key in path[:-1]:
                node = node[key]
            del node[path[-1]]
            return summary
        return edit

    return {
        # a known kind with a missing field
        "grid field": (drop(["planners", 0, "success_rate"]), "planners[0].success_rate is missing (grid study summary)"),
        "grid map": (drop(["meta", "map"]), "meta.map is missing (grid study summary)"),
        "grid type": (lambda s: {**s, "planners": [{**s["planners"][0], "turns": "many"}]},
                      "planners[0].turns is a string, not a number or null (grid study summary)"),
        # meta that is not an object
        "meta list": (lambda s: {**s, "meta": [1, 2]}, "meta is a list, not an object (grid study summary)"),
        "energy meta": (lambda s: {"meta": "x", "fits": {}}, "meta is a string, not an object (energy study summary)"),
        "energy field": (lambda s: {"meta": {"controllers": []}, "fits": {}}, "meta.maps is missing (energy study summary)"),
        # mixed records
        "mixed": (lambda s: {"records": [{"a": 1}, 3, "x"]}, "records[1] is a number among records (objects)"),
        "mixed list": (lambda s: [{"a": 1}, [2]], "records[1] is a list among records (objects)"),
        # not a summary at all
        "scalar": (lambda s: 3, "a number is not a summary (an object or a list of records)"),
        "deep": (lambda s: "[" * 100_000 + "]" * 100_000, "nested too deeply to be a summary"),
        "not json": (lambda s: "{\"meta\": ", "not readable JSON"),
    }


@pytest.mark.parametrize("case", list(_bad_cases()))
def test_a_malformed_summary_is_skipped_with_one_line_naming_the_file(tmp_path, capsys, case):
    edit, says = _bad_cases()[case]
    results = tmp_path / "results"
    write_run(results, "lars_map1", grid_summary())
    summary = edit(grid_summary())
    bad = write_run(results, "bad", summary if isinstance(summary, str) else json.dumps(summary))
    text, err = build(results, capsys)
    line = f"{bad / 'summary.json'}: skipped, {says}"
    assert len(err) == 1 and err[0].startswith(line), err
    assert f"- {err[0]}" in text  # listed in the report too
    assert "### Table 2: lars_map1 (run `lars_map1/`)" in text  # the good run is still reported
    assert "(run `bad/`)" not in text


def test_a_summary_that_is_not_utf8_is_skipped(tmp_path, capsys):
    results = tmp_path / "results"
    (results / "bin").mkdir(parents=True)
    (results / "bin" / "summary.json").write_bytes(b"\xff\xfe{")
    text, err = build(results, capsys)
    assert err == [f"{results / 'bin' / 'summary.json'}: skipped, not UTF-8 text (invalid start byte at byte 0)"]


@pytest.mark.parametrize("content, says", [
    ("{not json", "not readable JSON"),
    ("[1, 2]", "it is a list, not an object"),
    ('{"lars_map1": 5}', "entry 'lars_map1' is a number, not an object"),
    ('{"lars_map1": {"seconds": "long"}}', "seconds is a string, not a number or null"),
])
def test_a_corrupt_timings_file_is_skipped_with_one_line(tmp_path, capsys, content, says):
    results = tmp_path / "results"
    write_run(results, "lars_map1", grid_summary())
    (results / "timings.json").write_text(content)
    text, err = build(results, capsys)
    assert len(err) == 1 and err[0].startswith(f"{results / 'timings.json'}: skipped, ") and says in err[0], err
    assert "timings.json could not be used" in text
    (results / "timings.json").write_text('{"lars_map1": {"seconds": 12.4, "status": "ok"}}')
    assert "| lars_map1 | 12 | ok |" in build(results, capsys)[0]


def test_experiments_all_starts_a_new_timings_file_over_a_corrupt_one(tmp_path, monkeypatch, capsys):
    from qlmujoco.studies import run_all

    results = tmp_path / "results"
    results.mkdir()
    (results / "timings.json").write_text("{not json")
    monkeypatch.setattr(run_all, "run_one", lambda name, results, extra: {"seconds": 3.0, "status": "ok", "command": name})
    assert run_all.main(["--results", str(results), "--only", "lars_map2"]) == 0
    assert "timings.json: skipped, not readable JSON" in capsys.readouterr().out
    assert json.loads((results / "timings.json").read_text())["lars_map2"]["seconds"] == 3.0


def test_a_results_folder_the_report_cannot_write_is_refused(tmp_path, capsys):
    results = tmp_path / "results"
    write_run(results, "lars_map1", grid_summary())
    (results / "REPORT.md").mkdir()  # unwritable even for root
    with pytest.raises(SystemExit) as exit_:
        report.main(["--results", str(results)])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith(f"{results / 'REPORT.md'} is not a file")


def test_a_folder_refusing_writes_is_refused_before_anything_is_read(tmp_path, capsys, monkeypatch):
    results = tmp_path / "results"
    write_run(results, "lars_map1", grid_summary())

    def refuse(self, data):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(report.FilePath, "write_bytes", refuse)  # what a read-only folder does to a non-root user
    monkeypatch.setattr(report, "load_runs", lambda results: pytest.fail("read before the check"))
    with pytest.raises(SystemExit) as exit_:
        report.main(["--results", str(results)])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith(
        f"--results {results}: cannot write REPORT.md there (Permission denied)")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_results_folder_is_refused(tmp_path, capsys):
    results = tmp_path / "results"
    write_run(results, "lars_map1", grid_summary())
    results.chmod(0o555)
    try:
        with pytest.raises(SystemExit) as exit_:
            report.main(["--results", str(results)])
    finally:
        results.chmod(0o755)
    assert exit_.value.code == 2
    assert "cannot write REPORT.md there" in capsys.readouterr().err.strip().splitlines()[-1]


def test_a_new_kind_of_summary_slots_in_as_one_function(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(report_kinds, "KINDS", list(report_kinds.KINDS))

    @report.kind("speed study", matches=report.study_is("speed"), fields={"meta": dict, "rows": list,
                                                                             "rows[].seconds": report.NUMBER})
    def speed_sections(runs):
        return [line for run in runs for line in
                (run.heading("Speed study"), "", run.provenance(), "",
                 f"{len(run.summary['rows'])} rows, {sum(r['seconds'] for r in run.summary['rows']):.1f} s", "")]

    results = tmp_path / "results"
    write_run(results, "speed", {"meta": {"study": "speed"}, "rows": [{"seconds": 1.5}, {"seconds": 2}]})
    write_run(results, "speed_bad", {"meta": {"study": "speed"}, "rows": [{"seconds": "x"}]})
    write_run(results, "other", {"rows": [{"seconds": 1}]})  # no meta.study: the generic section
    text, err = build(results, capsys)
    assert "## Speed study (run `speed/`)" in text and "2 rows, 3.5 s" in text
    assert err == [f"{results / 'speed_bad' / 'summary.json'}: skipped, rows[0].seconds is a string, not a number "
                   "(speed study summary)"]
    # sections in registration order, the generic one last
    assert text.index("## Speed study") < text.index("## Other results (run `other/`)") < text.index("## Run times")


def test_a_section_that_fails_on_an_unchecked_field_skips_that_run_only(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(report_kinds, "KINDS", list(report_kinds.KINDS))

    @report.kind("fragile", matches=report.study_is("fragile"))
    def fragile_sections(runs):
        return [f"## Fragile (run `{run.name}/`): {run.summary['meta']['value'] * 2}" for run in runs]

    results = tmp_path / "results"
    write_run(results, "good", {"meta": {"study": "fragile", "value": 2}})
    write_run(results, "broken", {"meta": {"study": "fragile"}})
    text, err = build(results, capsys)
    assert "## Fragile (run `good/`): 4" in text and "## Fragile (run `broken/`)" not in text
    assert err == [f"{results / 'broken' / 'summary.json'}: skipped, its fragile section cannot read it (KeyError: 'value')"]


@pytest.mark.parametrize("summary, fields, problem", [
    ({"a": {"b": 1}}, {"a.b": int}, None),
    ({"a": {}}, {"a.b": int}, "a.b is missing"),
    ({"a": {}}, {"a.b": (int, type(None))}, None),  # optional
    ({"a": [{"b": 1}, {"b": 2.5}]}, {"a[].b": int}, "a[1].b is a number, not an integer"),
    ({"a": [{"b": True}]}, {"a[].b": report.NUMBER}, "a[0].b is a boolean"),
    ({"a": 5}, {"a[]": dict}, "a is a number, not a list"),
    ([1], {"a": int}, "the summary is a list, not an object"),
])
def test_field_checks(summary, fields, problem):
    assert report.check_fields(summary, fields) == problem


def speed_summary():
    """A hand-made speed-study summary as issue 24's rewrite writes it: one map, one controller, two
    speeds, least_energy and best for the model's electronics (15 W), no physics checks."""
    def record(speed, battery, tracking_max):
        return {"map": "lars_map1", "controller": "vector_field", "acceleration_m_s2": 0.3, "electronics_w": 15.0,
                "speed_m_s": speed, "runs": 4, "success_rate": 1.0, "success_low": 0.51, "success_high": 1.0,
                "timed_out": 0, "time_s": 100.0, "battery_energy_j": battery, "electronics_energy_j": 1500.0,
                "cruise_energy_j": 100.0, "ramp_energy_j": 2.0, "in_place_energy_j": 30.0, "corner_energy_j": 9.0,
                "cruise_time_s": 80.0, "ramp_time_s": 2.0, "in_place_time_s": 10.0, "corner_time_s": 8.0,
                "tracking_rms_m": 0.01, "tracking_max_m": tracking_max, "shelf_contacts": 0}

    meta = {"maps": ["lars_map1"], "controllers": ["vector_field"], "speeds": [0.12, 0.8], "starts": {"lars_map1": 4},
            "seed": 0, "planners": ["ql"], "gain_rule": "the profiled law", "accuracy_constraint": "tracking max < cell",
            "means": "means over the successful runs", "run_time_s": 10.0, "electronics_power_w": 15.0}
    least = {"map": "lars_map1", "controller": "vector_field", "acceleration_m_s2": 0.3, "electronics_w": 15.0,
             "viscous_w_s2_m2": 0.0, "determined": True, "speed_m_s": 0.8, "battery_energy_j": 777.3, "at_top": True,
             "baseline_battery_energy_j": 1913.5, "saving": 1 - 777.3 / 1913.5, "failed_speeds_m_s": []}
    best = {"map": "lars_map1", "controller": "vector_field", "acceleration_m_s2": 0.3, "electronics_w": 15.0,
            "limit": "tracking max < 5.95 cm", "clearance_m": 0.0595, "feasible": True, "speed_m_s": 0.12,
            "battery_energy_j": 1913.5, "tracking_max_m": 0.04, "binds_at_m_s": [0.8], "baseline_speed_m_s": 0.12,
            "baseline_battery_energy_j": 1913.5, "baseline_feasible": True, "saving": 0.0}
    return {"records": [record(0.12, 1913.5, 0.04), record(0.8, 777.3, 0.07)], "least_energy": [least],
            "best": [best], "electronics": [], "drag": [dict(least, viscous_w_s2_m2=1.0, battery_energy_j=790.0)],
            "power_curve": [],
            "physics": {"timestep": [], "heading_gain": []}, "pareto": [], "turn_cell": [], "ranking": [], "meta": meta}


def test_the_speed_section_shows_least_energy_and_the_constrained_answer_with_its_limit(tmp_path, capsys):
    results = tmp_path / "results"
    write_run(results, "speed_study", speed_summary())
    text, err = build(results, capsys)
    assert err == []
    part = text[text.index("## Speed study (run `speed_study/`)"):text.index("## Run times")]
    assert "heading-gain" not in part and "Not run" not in part  # the stale heading is gone
    # least_energy's row: 0.8 m/s at the fastest speed run, 777 J against 1914 J, 1 - 777.3 / 1913.5 = 59 % less
    no_limit = part[part.index("### Least battery energy with no accuracy limit"):part.index("within the accuracy")]
    assert "| lars_map1 | vector_field | 0.3 | 15 | 0 | 0.80 (the fastest run) | 777 | 1914 | 59 % | - |" in no_limit
    assert "| 15 | 1 | 0.80 (the fastest run) | 790 |" in no_limit  # the drag's row after it
    # best: 0.12 m/s within the limit it names, which binds at 0.8 m/s
    limited = part[part.index("### Least battery energy within the accuracy limit"):part.index("### The answer")]
    assert "Limit: tracking max < 5.95 cm." in limited
    assert "| 0.12 | 1914 | 1914 | 0 % | 4.00 | 5.95 | 0.8 |" in limited
    assert "For energy, lars_map1, vector_field, 0.3 m/s^2: 0.8 m/s (the fastest run" in part


def test_a_speed_summary_from_before_the_profiled_law_is_still_reported(tmp_path, capsys):
    old = speed_summary()
    del old["least_energy"], old["drag"], old["electronics"]
    old["best"] = [{"map": "lars_map1", "controller": "vector_field", "speed_m_s": 0.12, "electronics_factor": 1.0}]
    for r in old["records"]:
        for k in ("acceleration_m_s2", "electronics_w", "timed_out", "electronics_energy_j", "cruise_energy_j"):
            del r[k]
        r["motor_energy_j"] = 200.0
    results = tmp_path / "results"
    write_run(results, "old_speed", old)
    text, err = build(results, capsys)
    assert err == []  # not skipped
    part = text[text.index("## Speed study (run `old_speed/`)"):]
    assert "Records written before the profiled law" in part
    assert "| lars_map1 | vector_field | 0.8 | 4 | 100.0 | 100.0 | 777 | 200.0 | 1.00 | 7.00 | 0 |" in part
    assert part.count("Not in this summary (written before the profiled law of issue 24)") == 2
