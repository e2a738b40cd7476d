"""paths.png wraps its panels into rows, so the figure has a screen's shape on any map."""

from PIL import Image

from qlmujoco import Pose
from qlmujoco.grid import parse_map
from qlmujoco.mdp import build_mdp
from qlmujoco.planners import DISPLAY_NAMES, planners_for
from qlmujoco.report import PATHS_EXTRA_H, panel_grid, plot_paths

SMALL = "name: small\n........\n.#..#.1.\n..2.....\n.#..#...\n....3...\n"
"""5 rows x 8 columns: the shape on which one row of five panels was 4,380 x 732 pixels."""


def test_the_panels_take_the_grid_closest_to_a_screens_shape():
    # lars_map1, 16 x 10 cells: panels 3.38 x 4.6 in. By hand, width / height against 1.6 for
    # 1 to 5 columns: 0.14, 0.44, 0.95, 1.26, 2.77; 1.26 is nearest by ratio (1.6 / 1.26 = 1.27
    # against 2.77 / 1.6 = 1.73): two rows of four.
    assert panel_grid(5, 4.6 * 11 / 17 + 0.4, 4.6, PATHS_EXTRA_H) == (2, 4)
    # 5 x 8 cells: panels 7.3 x 4.6 in; 2 and 3 columns give 0.95 and 2.05: two rows of three.
    assert panel_grid(5, 7.3, 4.6, PATHS_EXTRA_H) == (2, 3)
    assert panel_grid(1, 7.3, 4.6, PATHS_EXTRA_H) == (1, 1)
    # Square panels, square screen: 2 x 2 for three (one empty) beats 1 x 3 and 3 x 1.
    assert panel_grid(3, 1.0, 1.0, 0.0, aspect=1.0) == (2, 2)


def test_five_planners_on_a_small_wide_map_make_two_rows_of_three(tmp_path):
    grid_map = parse_map(SMALL)
    path = planners_for(build_mdp(grid_map, "lars2023"))["dijkstra"](Pose(0, 0, 0))
    names = ["ql", "dijkstra", "astar", "bfs", "optimal"]
    plot_paths(tmp_path / "paths.png", grid_map, {n: path for n in names}, DISPLAY_NAMES, title="small")
    width, height = Image.open(tmp_path / "paths.png").size
    # panels 4.6 * 9 / 6 + 0.4 = 7.3 in wide; 3 of them, 2 rows of 4.6 in and 1.5 in more; 120 dpi
    assert (width, height) == (round(3 * 7.3 * 120), round((2 * 4.6 + 1.5) * 120))
