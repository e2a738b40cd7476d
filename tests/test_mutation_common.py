"""The studies' shared option types at their boundaries (qlmujoco.studies.common; issue 26, the
mutation run): the least count allowed is accepted and the one below refused; a finite number's
open and closed ends as documented."""

import argparse
import math

import pytest

from qlmujoco.studies.common import count, finite


def refused(parse, text, says):
    with pytest.raises(argparse.ArgumentTypeError, match=says):
        parse(text)


def test_a_count_accepts_its_least_value_and_refuses_the_one_below():
    jobs = count("--jobs")
    assert jobs("1") == 1 and jobs("40") == 40
    refused(jobs, "0", r"--jobs must be at least 1, got 0")
    seeds = count("--seeds", low=0)
    assert seeds("0") == 0
    refused(seeds, "-1", r"--seeds must be at least 0, got -1")
    refused(jobs, "1.5", r"--jobs must be an integer, got '1.5'")
    assert count("--n", allow_all=True)("all") == "all"
    refused(jobs, "all", r"--jobs must be an integer, got 'all'")


def test_a_finite_number_is_open_at_its_low_end_unless_told_and_closed_at_its_high_end():
    gamma = finite("--gamma", 0, 1)
    assert gamma("1") == 1.0 and gamma("1e-9") == 1e-9
    refused(gamma, "0", r"--gamma must be a finite number > 0 and <= 1, got '0'")
    refused(gamma, "1.0000001", r"--gamma must be a finite number > 0 and <= 1")
    closed = finite("--x", 0, low_open=False)
    assert closed("0") == 0.0
    refused(closed, "-1e-12", r"--x must be a finite number >= 0, got")
    for text in ("nan", "inf", "-inf"):
        refused(finite("--y", -math.inf), text, r"--y must be a finite number")
    refused(gamma, "x", r"--gamma must be a number, got 'x'")


def test_a_figure_that_fails_is_said_and_left_out_and_the_others_are_drawn(tmp_path):
    from qlmujoco.studies.common import draw_figures

    class Files:
        def __init__(self):
            self.added = []

        def add(self, path):
            self.added.append(path.name)

    def good(path):
        path.write_text("figure")

    def bad(path):
        raise RuntimeError("no font")

    said, files = [], Files()
    failed = draw_figures(tmp_path, files, (("a.png", good), ("b.png", bad), ("c.png", good)), said.append)
    assert failed == ["b.png"] and files.added == ["a.png", "c.png"]
    assert said == [f"error: could not draw {tmp_path / 'b.png'}: RuntimeError: no font"]
    assert (tmp_path / "c.png").read_text() == "figure" and not (tmp_path / "b.png").exists()
