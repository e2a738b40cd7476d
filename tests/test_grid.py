"""Map format, GridMap conventions and the shipped maps."""

import numpy as np
import pytest

from qlmujoco.grid import GridMap, MapError, load_map, parse_map

# Counts and target cells of the dissertation's maps (Batista, UFV 2025, Figures 2 and 8; the layouts
# recovered from the authors' public repositories), as written cell by cell in models/maps/.
SHIPPED = {
    "lars_map1": ((16, 10), 29, 131, ((6, 2), (4, 5), (14, 3), (12, 7))),
    "lars_map2": ((16, 10), 25, 135, ((3, 4), (7, 7), (10, 1), (13, 7))),
    "cba_library": ((11, 11), 32, 89, ((1, 7), (4, 5), (5, 1), (7, 9))),
}


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_maps_match_the_reference(name):
    shape, n_obstacles, n_free, targets = SHIPPED[name]
    m = load_map(name)
    assert m.shape == shape
    assert int(m.obstacles.sum()) == n_obstacles
    assert len(m.free_cells) == n_free
    assert m.targets == targets
    assert m.cell_size == 0.5
    assert m.name == name


def test_world_conventions():
    m = load_map("lars_map1")
    assert m.cell_to_world((0, 0)) == (0.25, 0.25)
    assert m.cell_to_world((15, 9)) == (7.75, 4.75)  # the 8 x 5 m arena
    assert m.extent == (8.0, 5.0)
    assert m.world_to_cell(7.9, 0.1) == (15, 0)
    for cell in m.free_cells[:20]:
        assert m.world_to_cell(*m.cell_to_world(cell)) == cell


def test_neighbours_follow_heading_order_and_skip_obstacles():
    m = parse_map("...\n.#.\n.1.\n")
    assert m.neighbours((0, 0)) == [(1, 0), (0, 1)]
    assert m.neighbours((0, 1)) == [(0, 2), (0, 0)]  # (1, 1) is an obstacle, (-1, 1) outside
    assert m.neighbours((2, 1)) == [(2, 2), (2, 0)]


def test_header_metadata_and_round_trip():
    text = "name: tiny\ncell_size: 0.7\n.1\n2.\n"
    m = parse_map(text)
    assert m.name == "tiny" and m.cell_size == 0.7
    assert dict(m.metadata) == {"name": "tiny", "cell_size": "0.7"}
    again = parse_map(m.to_text())
    assert again.content_hash == m.content_hash


def test_content_hash_is_stable_and_sensitive():
    a = parse_map("..1\n.#2\n")
    assert a.content_hash == parse_map("..1\n.#2\n", name="other").content_hash  # name is not content
    assert a.content_hash != parse_map("..1\n..2\n").content_hash  # obstacle
    assert a.content_hash != parse_map("..2\n.#1\n").content_hash  # target order
    assert a.content_hash != parse_map("cell_size: 1.0\n..1\n.#2\n").content_hash
    assert len(a.content_hash) == 64


def test_obstacles_are_read_only():
    m = parse_map(".1\n")
    with pytest.raises(ValueError):
        m.obstacles[0, 0] = True


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("...\n.x1\n", "<string>:2:2: unknown character 'x'"),
        ("..1\n..\n", "<string>:2: ragged row"),
        ("", "empty map"),
        ("name: nothing\n", "empty map"),
        ("...\n...\n", "no target"),
        ("1.1\n...\n", "<string>:1:3: target 1 appears twice"),
        ("1.3\n...\n", "gap: 2 is missing"),
        ("targets: 0,0 1,x\n...\n...\n", "<string>:1:14: target entry '1,x' is not ROW,COL"),
        ("targets: 0,0 2,1\n...\n...\n", "<string>:1:14: target 2 at (2, 1) lies outside the 2 x 3 grid"),
        ("targets: 0,0 1,1\n...\n.#.\n", "<string>:1:14: target 2 at (1, 1) is an obstacle cell"),
        ("targets: 0,0  0,2 0,0\n...\n", "<string>:1:19: target 3 at (0, 0) repeats target 1"),
        ("targets: 0,0\n..1\n", "<string>:2:3: a target digit in the grid, but line 1 lists the targets"),
        ("targets:\n...\n", "<string>:1: the 'targets:' header lists no target"),
        ("targets: 0,0 0,3\n.#..\n##..\n", "<string>:1:14: target 2 at (0, 3) is cut off"),
        ("1#.\n.#2\n", "<string>:2:3: target 2 at (1, 2) is cut off"),
        ("cell_size: abc\n.1\n", "<string>:1: cell_size must be a number"),
        ("cell_size: -1\n.1\n", "<string>:1: cell_size must be a positive number"),
        ("..1\n\n..2\n", "<string>:2: blank line inside the grid"),  # not "ragged row: 0 cells"
    ],
)
def test_parse_errors_name_line_and_column(text, fragment):
    with pytest.raises(MapError) as err:
        parse_map(text)
    assert fragment in str(err.value)


def test_a_targets_header_holds_any_number_of_targets_and_round_trips():
    """Twelve targets in a header: more than the digits can mark. A parser that drops the header or
    reorders it, or a to_text that writes digits 10 and up, fails here."""
    cells = [(0, c) for c in range(12)]
    text = "targets: " + " ".join(f"{r},{c}" for r, c in cells) + "\n" + "." * 12 + "\n" + "." * 12 + "\n"
    m = parse_map(text)
    assert m.targets == tuple(cells) and m.n_targets == 12
    again = parse_map(m.to_text())
    assert again.content_hash == m.content_hash and "targets: 0,0 0,1" in m.to_text()
    nine = parse_map("123456789\n.........\n")  # nine digits: allowed now, the MDP decides what it holds
    assert nine.n_targets == 9 and "targets:" not in nine.to_text()


def test_load_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("...\n.?1\n")
    with pytest.raises(MapError, match=r"bad\.txt:2:2: unknown character"):
        load_map(bad)
    with pytest.raises(MapError, match="no such map file"):
        load_map(tmp_path / "missing.txt")
    (tmp_path / "folder.txt").mkdir()
    with pytest.raises(MapError, match=r"folder\.txt: cannot read the map file"):
        load_map(tmp_path / "folder.txt")
    (tmp_path / "latin1.txt").write_bytes("caf\xe9: 1\n.1\n".encode("latin-1"))
    with pytest.raises(MapError, match=r"latin1\.txt: not UTF-8 text"):
        load_map(tmp_path / "latin1.txt")


def test_gridmap_validates_direct_construction():
    with pytest.raises(MapError, match="not a free cell"):
        GridMap(obstacles=np.array([[True, False]]), targets=((0, 0),))
    with pytest.raises(MapError, match="targets"):
        GridMap(obstacles=np.zeros((2, 2), bool), targets=())


def test_target_region_excludes_cut_off_cells():
    m = parse_map("1.#.\n2.#.\n")
    assert m.target_region == frozenset({(0, 0), (0, 1), (1, 0), (1, 1)})


def test_a_leading_byte_order_mark_is_ignored(tmp_path):
    path = tmp_path / "bom.txt"
    path.write_bytes("\ufeffcell_size: 1.0\nname: bom_map\n.1\n".encode("utf-8"))
    m = load_map(path)
    assert m.cell_size == 1.0 and m.name == "bom_map"
    assert dict(m.metadata) == {"cell_size": "1.0", "name": "bom_map"}


def test_a_repeated_header_key_names_file_and_line(tmp_path):
    path = tmp_path / "twice.txt"
    path.write_text("cell_size: 0.5\ntitle: x\ncell_size: 1.0\n.1\n")
    with pytest.raises(MapError, match=r"twice\.txt:3: header key 'cell_size' repeated \(first on line 1\)"):
        load_map(path)


@pytest.mark.parametrize("name", ["../../x", "..", ".", "a/b", "a\\b", "-rf", ".hidden", "", "x" * 101, "sp ace", "é"])
def test_unsafe_map_names_are_errors_naming_file_and_line(tmp_path, name):
    path = tmp_path / "named.txt"
    path.write_text(f"title: t\nname: {name}\n.1\n", encoding="utf-8")
    with pytest.raises(MapError, match=r"named\.txt:2: map name .* is not allowed"):
        load_map(path)


@pytest.mark.parametrize("name", ["lars_map1", "map-2.v3", "_x", "A" * 100, "9"])
def test_safe_map_names_are_kept(name):
    assert parse_map(f"name: {name}\n.1\n").name == name


def test_a_file_stem_becomes_a_safe_name(tmp_path):
    path = tmp_path / "my map (copy).txt"
    path.write_text(".1\n")
    assert load_map(path).name == "my_map__copy_"
    dotted = tmp_path / "..txt"  # stem "."
    dotted.write_text(".1\n")
    assert load_map(dotted).name == "_."
    with pytest.raises(MapError, match="map name '../x' is not allowed"):
        GridMap(obstacles=np.zeros((1, 2), bool), targets=((0, 0),), name="../x")


def brute_force_region(obstacles, start):
    """Free cells 4-connected to ``start``, by a plain breadth-first search."""
    rows, cols = obstacles.shape
    seen, queue = {start}, [start]
    while queue:
        r, c = queue.pop(0)
        for n in ((r + 1, c), (r, c + 1), (r - 1, c), (r, c - 1)):
            if 0 <= n[0] < rows and 0 <= n[1] < cols and not obstacles[n] and n not in seen:
                seen.add(n)
                queue.append(n)
    return seen


def test_connectivity_matches_a_brute_force_search_on_random_maps():
    rng = np.random.default_rng(7)
    cut_off_maps = 0
    for _ in range(300):
        rows, cols = (int(x) for x in rng.integers(1, 9, size=2))
        obstacles = rng.random((rows, cols)) < rng.uniform(0.1, 0.6)
        free = [tuple(int(v) for v in x) for x in np.argwhere(~obstacles)]
        if not free:
            continue
        k = int(rng.integers(1, min(4, len(free)) + 1))
        targets = [free[i] for i in rng.permutation(len(free))[:k]]
        grid = [["#" if o else "." for o in row] for row in obstacles]
        for i, (r, c) in enumerate(targets):
            grid[r][c] = str(i + 1)
        text = "\n".join("".join(row) for row in grid)
        region = brute_force_region(obstacles, targets[0])
        if not all(t in region for t in targets):
            cut_off_maps += 1
            with pytest.raises(MapError, match="is cut off from target 1"):
                parse_map(text)
            continue
        m = parse_map(text)
        assert m.target_region == frozenset(region)
        assert np.array_equal(m.target_region_mask, np.array([[(r, c) in region for c in range(cols)] for r in range(rows)]))
        probe = free[int(rng.integers(len(free)))]
        assert m.reachable_from(probe) == brute_force_region(obstacles, probe)
        assert all(m.in_target_region(cell) == (cell in region) for cell in free + [(-1, 0), (rows, cols)])
    assert cut_off_maps > 20  # both branches were exercised
