"""Portable Float Map (PFM) read and write, the format of Middlebury, ETH3D and SceneFlow GT.

A PFM file is a text header (``Pf`` grey or ``PF`` color, ``width height``, then a scale
whose sign gives the byte order: negative = little endian) followed by raw float32 rows
stored **bottom-up**. The readers here return top-down arrays, as images are indexed.
"""

from pathlib import Path
from typing import Union

import numpy as np

PathLike = Union[str, Path]


class PfmError(ValueError):
    """A file is not a valid PFM; the message names the file and what is wrong."""


def _read_header_token(stream, path) -> bytes:
    """Read one whitespace-separated header token (PFM allows spaces or newlines)."""
    token = b""
    while True:
        char = stream.read(1)
        if not char:
            raise PfmError(f"{path}: PFM header ends early; the file is truncated.")
        if char.isspace():
            if token:
                return token
            continue
        token += char


def read_pfm(path: PathLike) -> np.ndarray:
    """Read a PFM as a top-down float32 array: H×W for ``Pf``, H×W×3 for ``PF``."""
    path = Path(path)
    with path.open("rb") as stream:
        magic = _read_header_token(stream, path)
        if magic not in (b"Pf", b"PF"):
            raise PfmError(f"{path}: not a PFM file (magic {magic[:8]!r}, expected Pf or PF).")
        try:
            width = int(_read_header_token(stream, path))
            height = int(_read_header_token(stream, path))
            scale = float(_read_header_token(stream, path))
        except ValueError as error:
            raise PfmError(f"{path}: malformed PFM header ({error}).") from None
        if width <= 0 or height <= 0 or scale == 0.0:
            raise PfmError(f"{path}: invalid PFM header {width}x{height} scale {scale}.")
        channels = 3 if magic == b"PF" else 1
        dtype = np.dtype("<f4") if scale < 0 else np.dtype(">f4")
        count = width * height * channels
        payload = stream.read(count * 4)
    if len(payload) != count * 4:
        raise PfmError(
            f"{path}: PFM payload has {len(payload)} bytes, the header promises {count} floats "
            f"({width}x{height}x{channels}); the file is truncated."
        )
    data = np.frombuffer(payload, dtype=dtype)
    shape = (height, width, channels) if channels == 3 else (height, width)
    return np.ascontiguousarray(data.reshape(shape)[::-1]).astype(np.float32)


def write_pfm(path: PathLike, image: np.ndarray, little_endian: bool = True) -> None:
    """Write an H×W or H×W×3 array as PFM (bottom-up rows), keeping NaN and inf."""
    image = np.asarray(image, dtype=np.float32)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise PfmError(f"write_pfm: expected H×W or H×W×3, got shape {image.shape}.")
    magic = b"PF" if image.ndim == 3 else b"Pf"
    height, width = image.shape[:2]
    dtype = np.dtype("<f4") if little_endian else np.dtype(">f4")
    scale = -1.0 if little_endian else 1.0
    with Path(path).open("wb") as stream:
        stream.write(magic + b"\n" + f"{width} {height}\n{scale}\n".encode("ascii"))
        stream.write(np.ascontiguousarray(image[::-1]).astype(dtype).tobytes())
