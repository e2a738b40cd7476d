"""ROS map_server and MovingAI maps (qlmujoco.map_import), on small hand-made files whose converted
grids are drawn here by hand."""

import numpy as np
import pytest
from PIL import Image

from qlmujoco import load_map
from qlmujoco.grid import MapError
from qlmujoco.map_import import (FREE, OCCUPIED, UNKNOWN, grid_from_pixels, import_map, inflate, load_any_map,
                                 read_movingai, read_ros_yaml, ros_pixel_classes)

YAML = "image: {image}\nresolution: {res}\norigin: [0.0, 0.0, 0.0]\noccupied_thresh: 0.65\nfree_thresh: 0.196\nnegate: {neg}\n"


def write_ros(tmp_path, pixels, res=0.1, negate=0, mode=None, image_mode=None, name="m"):
    """A YAML file and its image from an array of pixel values (uint8, (H, W) or (H, W, C))."""
    arr = np.asarray(pixels, dtype=np.uint8)
    suffix = ".pgm" if arr.ndim == 2 else ".png"
    Image.fromarray(arr, mode=image_mode).save(tmp_path / f"{name}{suffix}")
    text = YAML.format(image=f"{name}{suffix}", res=res, neg=negate) + (f"mode: {mode}\n" if mode else "")
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


def grid(text):
    return np.array([[ch == "#" for ch in line] for line in text.strip().splitlines()])


def test_trinary_thresholds_are_strict_and_negate_flips_the_value(tmp_path):
    """p = (255 - x) / 255: x = 89 gives p = 0.651 > 0.65 (occupied), x = 90 gives 0.647 (unknown),
    x = 205 gives 0.196 (not below free_thresh 0.196: unknown), x = 206 gives 0.192 (free).
    A comparison with >= or <=, or p computed from x without the flip, fails here."""
    x = [[89, 90, 205, 206, 0, 255]]
    classes = ros_pixel_classes(read_ros_yaml(write_ros(tmp_path, x)))
    assert classes.tolist() == [[OCCUPIED, UNKNOWN, UNKNOWN, FREE, OCCUPIED, FREE]]
    # negate 1: p = x / 255, so the mirrored values 255 - x classify as x did.
    flipped = ros_pixel_classes(read_ros_yaml(write_ros(tmp_path, [[255 - v for v in x[0]]], negate=1, name="n")))
    assert flipped.tolist() == classes.tolist()


def test_scale_mode_reads_transparency_as_unknown_and_raw_mode_reads_percent(tmp_path):
    rgba = np.array([[[255, 255, 255, 255], [255, 255, 255, 128], [0, 0, 0, 255], [120, 120, 120, 255]]])
    scale = ros_pixel_classes(read_ros_yaml(write_ros(tmp_path, rgba, mode="scale", image_mode="RGBA")))
    assert scale.tolist() == [[FREE, UNKNOWN, OCCUPIED, OCCUPIED]]  # 120: graded occupancy 0.53, not free
    trinary = ros_pixel_classes(read_ros_yaml(write_ros(tmp_path, rgba, image_mode="RGBA", name="t")))
    assert trinary.tolist() == [[FREE, FREE, OCCUPIED, UNKNOWN]]  # alpha ignored
    raw = ros_pixel_classes(read_ros_yaml(write_ros(tmp_path, [[0, 19, 20, 100, 101, 255]], mode="raw", name="r")))
    assert raw.tolist() == [[FREE, OCCUPIED, OCCUPIED, OCCUPIED, UNKNOWN, UNKNOWN]]


def test_raw_mode_is_free_only_at_occupancy_0_as_map_server_publishes_it(tmp_path):
    """Raw: the value is the occupancy (ROS wiki: "output x for each pixel"; Nav2: 0 free, 100
    occupied, 101 and above unknown); free_thresh 0.196 plays no part, so 1 to 19 % (free under a
    threshold) is occupied. negate flips the value first (255 - x). Colour: the channels' integer
    mean, so (1, 0, 0) is 0 (free) and (2, 1, 0) is 1 (occupied)."""
    x = [[0, 1, 19, 20, 99, 100, 101, 254, 255]]
    want = [[FREE, OCCUPIED, OCCUPIED, OCCUPIED, OCCUPIED, OCCUPIED, UNKNOWN, UNKNOWN, UNKNOWN]]
    assert ros_pixel_classes(read_ros_yaml(write_ros(tmp_path, x, mode="raw"))).tolist() == want
    flipped = [[255 - v for v in x[0]]]
    assert ros_pixel_classes(read_ros_yaml(write_ros(tmp_path, flipped, negate=1, mode="raw", name="n"))).tolist() == want
    rgb = np.array([[[1, 0, 0], [2, 1, 0], [0, 0, 0]]])
    assert ros_pixel_classes(read_ros_yaml(write_ros(tmp_path, rgb, mode="raw", name="c"))).tolist() == [
        [FREE, OCCUPIED, FREE]]


def test_colour_pixels_are_the_mean_of_their_channels(tmp_path):
    rgb = np.array([[[255, 255, 0], [255, 255, 255]]])  # mean 170: p = 0.333, unknown
    classes = ros_pixel_classes(read_ros_yaml(write_ros(tmp_path, rgb)))
    assert classes.tolist() == [[UNKNOWN, FREE]]


def test_inflation_is_a_disc_of_pixel_centres():
    """Radius 2 px: (dy, dx) = (1, 1) and (2, 0) are in, (2, 1) (distance 2.24) is out."""
    blocked = np.zeros((7, 7), dtype=bool)
    blocked[3, 3] = True
    got = inflate(blocked, 2.0)
    expect = np.array([[(r - 3) ** 2 + (c - 3) ** 2 <= 4 for c in range(7)] for r in range(7)])
    assert (got == expect).all() and int(got.sum()) == 13
    assert (inflate(blocked, 0.9) == blocked).all()


def test_a_cell_is_free_only_if_every_pixel_it_overlaps_is_free():
    """2.5 pixels per cell: cell 1 covers pixels 2..4 (pixel 2 straddles cells 0 and 1), so one
    blocked pixel 2 blocks both; the 5 x 5 image gives 2 x 2 cells."""
    blocked = np.zeros((5, 5), dtype=bool)
    blocked[2, 4] = True
    cells = grid_from_pixels(blocked, resolution=0.1, cell_size=0.25, robot_radius=0.0)
    assert cells.tolist() == [[False, True], [False, True]]
    # 6 pixels at 0.25 m cells of 0.1 m pixels: 3 cells, the last reaching past the image (unknown).
    cells = grid_from_pixels(np.zeros((6, 6), dtype=bool), 0.1, 0.25, 0.0)
    assert cells.shape == (3, 3) and cells[:, 2].all() and cells[2, :].all() and not cells[:2, :2].any()


def room(tmp_path, gap=(7, 13)):
    """20 x 20 pixels of 0.1 m: a wall across row 10 with a doorway at columns gap, and 2 x 5
    unknown pixels in the top right corner."""
    a = np.full((20, 20), 254, np.uint8)
    a[10, :] = 0
    a[10, gap[0]:gap[1]] = 254
    a[0:2, 15:20] = 205
    return write_ros(tmp_path, a, name="room")


def test_a_ros_map_converted_with_inflation_matches_the_hand_drawn_grid(tmp_path):
    """0.2 m cells (2 px), robot radius 0.1 m (1 px): the wall and the unknown corner grow by one
    pixel, which closes the cells beside the doorway and blocks a third column of the corner."""
    m = import_map(room(tmp_path), 0.2, [(0, 0), (9, 9)], robot_radius=0.1)
    assert (m.obstacles == grid("""
.......###
.......###
..........
..........
####..####
####..####
..........
..........
..........
..........""")).all()
    assert m.cell_size == 0.2 and m.targets == ((0, 0), (9, 9)) and m.name == "room"


def test_free_space_that_splits_when_inflated_is_an_error_naming_the_target(tmp_path):
    path = room(tmp_path)
    with pytest.raises(MapError, match=r"room\.yaml: target 2 at \(9, 9\) is cut off from target 1 .*splits"):
        import_map(path, 0.2, [(0, 0), (9, 9)], robot_radius=0.25)
    with pytest.raises(MapError, match=r"target 1 at \(0, 9\) is an obstacle cell after conversion"):
        import_map(path, 0.2, [(0, 9), (9, 9)], robot_radius=0.1)
    with pytest.raises(MapError, match=r"target 2 at \(10, 0\) lies outside the converted 10 x 10 grid"):
        import_map(path, 0.2, [(0, 0), (10, 0)], robot_radius=0.1)


def test_unreachable_pockets_become_obstacles_unless_kept(tmp_path):
    path = room(tmp_path, gap=(0, 0))  # no doorway: the lower half is cut off
    m = import_map(path, 0.5, [(0, 0)], robot_radius=0.0)
    assert m.obstacles[3:].all()
    kept = import_map(path, 0.5, [(0, 0)], robot_radius=0.0, keep_unreachable=True)
    assert not kept.obstacles[3:].any()


@pytest.mark.parametrize("text, fragment", [
    ("image: m.pgm\nresolution: [1\n", r"m\.yaml:3:1: not valid YAML"),
    ("image: m.pgm\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\nnegate: 0\n", "missing required key 'resolution'"),
    ("image: m.pgm\nresolution: -0.1\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\nnegate: 0\n",
     r"m\.yaml:2: resolution must be a number in \(0, inf\]"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\nnegate: 0\n",
     r"m\.yaml:3: origin must be \[x, y, yaw\]"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\noccupied_thresh: 0.2\nfree_thresh: 0.65\nnegate: 0\n",
     r"m\.yaml:5: free_thresh 0.65 is above occupied_thresh 0.2"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\nnegate: 2\n",
     r"m\.yaml:6: negate must be 0 or 1"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\nnegate: 0\nmode: grey\n",
     r"m\.yaml:7: mode must be one of trinary, scale, raw"),
    ("image: gone.pgm\nresolution: 0.1\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\nnegate: 0\n",
     r"m\.yaml:1: image 'gone.pgm': no such file"),
    # A key given twice: refused with its line (PyYAML would silently keep the last, 0.1).
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nresolution: 0.1\noccupied_thresh: 0.65\nfree_thresh: 0.2\n"
     "negate: 0\n", r"m\.yaml:4: key 'resolution' given twice \(first on line 2\)"),
])
def test_malformed_ros_yaml_names_file_and_line(tmp_path, text, fragment):
    Image.fromarray(np.full((2, 2), 255, np.uint8)).save(tmp_path / "m.pgm")
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(MapError, match=fragment):
        read_ros_yaml(tmp_path / "m.yaml")


def test_an_image_that_is_not_an_image_is_an_error_naming_it(tmp_path):
    (tmp_path / "m.pgm").write_text("not an image")
    (tmp_path / "m.yaml").write_text(YAML.format(image="m.pgm", res=0.1, neg=0))
    with pytest.raises(MapError, match=r"m\.yaml: image 'm\.pgm': cannot read it as an image"):
        import_map(tmp_path / "m.yaml", 0.5, [(0, 0)])


MOVINGAI = "type octile\nheight 4\nwidth 5\nmap\n..@..\n.T...\n.....\nGGWS.\n"


def test_movingai_characters_follow_the_benchmark(tmp_path):
    (tmp_path / "w.map").write_text(MOVINGAI)
    assert (read_movingai(tmp_path / "w.map") == grid("..#..\n.#...\n.....\n..#..")).all()
    m = import_map(tmp_path / "w.map", 0.5, [(0, 0), (2, 4)])  # one tile a cell: no inflation reaches a neighbour
    assert (m.obstacles == grid("..#..\n.#...\n.....\n..#..")).all()
    coarse = import_map(tmp_path / "w.map", 1.0, [(1, 0)], tile_size=0.5, robot_radius=0.0)
    assert (coarse.obstacles == grid("###\n.##")).all()  # 2 x 2 tiles a cell; the last column reaches past the map


def test_league_warehouse_map_reads(tmp_path):
    """The League's warehouse_small: 'E' endpoints and 'S' storage faces free, '@' blocked, as the
    start kit's Grid.cpp reads it (its free cells counted by hand from the text)."""
    from qlmujoco.grid import MAPS_DIR

    path = MAPS_DIR / "league" / "warehouse.domain" / "maps" / "warehouse_small.map"
    rows = path.read_text().splitlines()[4:]
    blocked = read_movingai(path)
    assert blocked.shape == (33, 57)
    assert (~blocked).sum() == sum(ch in ".ES" for row in rows for ch in row) == 1277
    assert not blocked[1, 5] and rows[1][5] == "E" and not blocked[7, 8] and rows[7][8] == "S"


@pytest.mark.parametrize("text, fragment", [
    ("typ octile\nheight 4\n", r"w\.map:1: expected 'type NAME'"),
    ("type octile\nheight four\nwidth 5\nmap\n", r"w\.map:2: height must be a whole number"),
    ("type octile\nheight 2\nwidth 3\nmaps\n...\n...\n", r"w\.map:4: expected 'map'"),
    ("type octile\nheight 2\nwidth 3\nmap\n...\n", r"w\.map: 1 map rows after line 4, but line 2 says height 2"),
    ("type octile\nheight 2\nwidth 3\nmap\n...\n..\n", r"w\.map:6: 2 characters, but line 3 says width 3"),
    ("type octile\nheight 2\nwidth 3\nmap\n...\n.x.\n", r"w\.map:6:2: unknown character 'x'"),
    ("type octile\nheight 1\nwidth 3\nmap\n...\n...\n", r"w\.map:6: a map row past the height 1"),
])
def test_malformed_movingai_maps_name_file_line_and_column(tmp_path, text, fragment):
    (tmp_path / "w.map").write_text(text)
    with pytest.raises(MapError, match=fragment):
        read_movingai(tmp_path / "w.map")


def test_load_any_map_asks_for_what_an_imported_map_needs(tmp_path):
    (tmp_path / "w.map").write_text(MOVINGAI)
    with pytest.raises(MapError, match="needs --cell-size and --targets"):
        load_any_map(str(tmp_path / "w.map"))
    with pytest.raises(MapError, match="apply to imported maps"):
        load_any_map("lars_map1", 0.5, [(0, 0)])
    assert load_any_map("lars_map1").name == "lars_map1"


def test_convert_map_writes_a_file_that_loads_as_the_same_map(tmp_path, capsys):
    from qlmujoco.studies.convert_map import main

    (tmp_path / "w.map").write_text(MOVINGAI)
    out = tmp_path / "w.txt"
    assert main([str(tmp_path / "w.map"), "--cell-size", "0.5", "--targets", "0,0", "2,4", "-o", str(out)]) == 0
    m = import_map(tmp_path / "w.map", 0.5, [(0, 0), (2, 4)])
    assert load_map(out).content_hash == m.content_hash
    assert main([str(tmp_path / "w.map"), "--cell-size", "0.5", "--targets", "0,2", "-o", str(out)]) == 2
    assert "target 1 at (0, 2) is an obstacle cell" in capsys.readouterr().err


def test_the_scene_command_exports_an_imported_map(tmp_path):
    import mujoco

    from qlmujoco.scene import main as scene_main

    (tmp_path / "w.map").write_text(MOVINGAI)
    out = tmp_path / "w.xml"
    assert scene_main([str(tmp_path / "w.map"), "--cell-size", "0.5", "--targets", "0,0", "2,4", "-o", str(out)]) == 0
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.nbody > 1
