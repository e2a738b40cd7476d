"""A 16-bit PGM classifies as the 8-bit image with the same occupancies (qlmujoco.map_import;
issue 26, the mutation run). The 16-bit file is written here byte by byte (netpbm's P5 with
maxval 65535, two bytes a sample, most significant first), not by the library under test."""

import numpy as np
import pytest
from PIL import Image

from qlmujoco.map_import import FREE, OCCUPIED, read_ros_yaml, ros_pixel_classes

YAML = ("image: {image}\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\noccupied_thresh: 0.65\n"
        "free_thresh: 0.196\nnegate: {negate}\nmode: {mode}\n")


def write_pgm16(path, values):
    """P5, maxval 65535, big-endian samples."""
    values = np.asarray(values, dtype=">u2")
    h, w = values.shape
    path.write_bytes(f"P5\n{w} {h}\n65535\n".encode() + values.tobytes())


def classes(tmp_path, name, image, negate, mode):
    yaml = tmp_path / f"{name}.yaml"
    yaml.write_text(YAML.format(image=image, negate=negate, mode=mode))
    return ros_pixel_classes(read_ros_yaml(yaml))


@pytest.mark.parametrize("mode", ["trinary", "scale"])
@pytest.mark.parametrize("negate", [0, 1])
def test_a_16_bit_pgm_classifies_as_the_8_bit_image_of_the_same_occupancy(tmp_path, mode, negate):
    """Every grey level v of 8 bits and its 16-bit equal v * 257 (occupancy (65535 - 257 v) / 65535
    = (255 - v) / 255): the same class for every pixel, the thresholds' neighbours 89/90 and
    205/206 included. Dividing by 256 instead of 257 turns 205 (unknown) into free."""
    v = np.arange(256).reshape(16, 16)
    Image.fromarray(v.astype(np.uint8)).save(tmp_path / "g8.pgm")
    write_pgm16(tmp_path / "g16.pgm", v * 257)
    eight = classes(tmp_path, "g8", "g8.pgm", negate, mode)
    sixteen = classes(tmp_path, "g16", "g16.pgm", negate, mode)
    np.testing.assert_array_equal(sixteen, eight)
    assert len(np.unique(eight)) == (3 if mode == "trinary" else 2)  # every class occurs


def test_a_16_bit_pgm_keeps_its_rows_and_columns(tmp_path):
    """A 2 x 3 image, black (occupied) at row 0 column 2 only: not transposed, not flipped."""
    write_pgm16(tmp_path / "r.pgm", [[65535, 65535, 0], [65535, 65535, 65535]])
    got = classes(tmp_path, "r", "r.pgm", 0, "trinary")
    assert got.tolist() == [[FREE, FREE, OCCUPIED], [FREE, FREE, FREE]]
