"""The seeded warehouse layouts (qlmujoco.layouts): connected, seeded, built as documented."""

import numpy as np
import pytest

from qlmujoco.layouts import WarehouseParams, pick_faces, warehouse_layout


def brute_force_components(obstacles):
    """Number of 4-connected components of free cells, by a plain Python flood fill."""
    rows, cols = obstacles.shape
    seen, count = set(), 0
    for r in range(rows):
        for c in range(cols):
            if obstacles[r, c] or (r, c) in seen:
                continue
            count += 1
            stack = [(r, c)]
            seen.add((r, c))
            while stack:
                a, b = stack.pop()
                for da, db in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    n = (a + da, b + db)
                    if 0 <= n[0] < rows and 0 <= n[1] < cols and not obstacles[n] and n not in seen:
                        seen.add(n)
                        stack.append(n)
    return count


@pytest.mark.parametrize("rows, cols, k, seed", [(10, 10, 4, 0), (13, 29, 8, 3), (40, 17, 1, 7), (6, 6, 3, 1),
                                                 (25, 25, 30, 2)])
@pytest.mark.parametrize("params", [WarehouseParams(), WarehouseParams(shelf_depth=1, shelf_length=3, aisle_width=1,
                                                                       cross_aisle_width=1, border=2,
                                                                       block_gap_probability=0.5)])
def test_layouts_are_connected_and_targets_lie_on_pick_faces(rows, cols, k, seed, params):
    """A layout whose free space splits (a band without cross-aisles, a block on the border) or a
    target on a shelf fails here."""
    m = warehouse_layout(rows, cols, k, seed, params)
    assert m.shape == (rows, cols) and m.n_targets == k
    assert brute_force_components(m.obstacles) == 1
    faces = pick_faces(m.obstacles)
    if faces.sum() >= k:
        assert all(faces[t] for t in m.targets)


def test_the_same_seed_gives_the_same_map_and_another_seed_another():
    a, b = warehouse_layout(30, 30, 5, 11), warehouse_layout(30, 30, 5, 11)
    assert a.content_hash == b.content_hash and a.name == "wh_30x30_k5_s11"
    assert warehouse_layout(30, 30, 5, 12).content_hash != a.content_hash


def test_blocks_aisles_and_border_where_the_parameters_put_them():
    """Hand count: 12 x 16, depth 2, length 4, aisles 1, cross-aisles 2, border 1, no gaps: bands
    start at rows 1, 4, 7 (each needs a free row after it; a band at 10 would end on row 11, the
    border), blocks at columns 1, 7 (a block at 13 would reach column 16, past the border)."""
    p = WarehouseParams(shelf_depth=2, shelf_length=4, aisle_width=1, cross_aisle_width=2, border=1,
                        block_gap_probability=0.0)
    m = warehouse_layout(12, 16, 1, 0, p)
    expect = np.zeros((12, 16), dtype=bool)
    for r in (1, 4, 7):
        for c in (1, 7):
            expect[r:r + 2, c:c + 4] = True
    assert (m.obstacles == expect).all()
    assert int(m.obstacles.sum()) == 3 * 2 * 2 * 4


def test_bad_parameters_are_errors_naming_the_field():
    with pytest.raises(ValueError, match="WarehouseParams.aisle_width"):
        WarehouseParams(aisle_width=0)
    with pytest.raises(ValueError, match="block_gap_probability"):
        WarehouseParams(block_gap_probability=1.0)
