"""PFM read/write: both byte orders, bottom-up rows, grey and color, NaN/inf preserved."""

import struct

import numpy as np
import pytest

from wave_stereo_ros.offline.pfm import PfmError, read_pfm, write_pfm


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("shape", [(3, 5), (4, 2, 3)])
def test_round_trip_keeps_values_orientation_and_specials(tmp_path, little_endian, shape):
    image = np.arange(np.prod(shape), dtype=np.float32).reshape(shape) * 0.5 - 3.0
    image.flat[1] = np.inf
    image.flat[2] = np.nan
    path = tmp_path / "image.pfm"
    write_pfm(path, image, little_endian=little_endian)
    back = read_pfm(path)
    assert back.dtype == np.float32 and back.shape == shape
    np.testing.assert_array_equal(back, image)  # NaN compares equal here, positions too


def test_hand_written_file_is_read_bottom_up_in_its_byte_order(tmp_path):
    # 2x2 big-endian (positive scale): the first stored row is the image's bottom row.
    payload = struct.pack(">4f", 3.0, 4.0, 1.0, 2.0)
    (tmp_path / "big.pfm").write_bytes(b"Pf\n2 2\n1.0\n" + payload)
    np.testing.assert_array_equal(read_pfm(tmp_path / "big.pfm"), [[1.0, 2.0], [3.0, 4.0]])
    payload = struct.pack("<4f", 3.0, 4.0, 1.0, 2.0)
    (tmp_path / "little.pfm").write_bytes(b"Pf 2 2 -1.0\n" + payload)  # spaces are legal too
    np.testing.assert_array_equal(read_pfm(tmp_path / "little.pfm"), [[1.0, 2.0], [3.0, 4.0]])


def test_written_header_and_layout_match_the_format(tmp_path):
    write_pfm(tmp_path / "a.pfm", np.array([[1.0, 2.0], [3.0, 4.0]]), little_endian=True)
    data = (tmp_path / "a.pfm").read_bytes()
    assert data.startswith(b"Pf\n2 2\n-1.0\n")
    assert struct.unpack("<4f", data[-16:]) == (3.0, 4.0, 1.0, 2.0)


def test_truncated_and_foreign_files_are_refused(tmp_path):
    (tmp_path / "short.pfm").write_bytes(b"Pf\n4 4\n-1.0\n" + b"\0" * 10)
    with pytest.raises(PfmError, match="truncated"):
        read_pfm(tmp_path / "short.pfm")
    (tmp_path / "png.pfm").write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(PfmError, match="not a PFM"):
        read_pfm(tmp_path / "png.pfm")
    with pytest.raises(PfmError, match="expected H×W"):
        write_pfm(tmp_path / "bad.pfm", np.zeros((2, 2, 2)))
