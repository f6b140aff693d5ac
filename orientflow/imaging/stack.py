"""Radiograph stacks: reading them, dark and flat correction, the attenuation image.

A stack is ``(frames, rows, cols)`` transmitted intensity: rows point down, column 0 is the
left edge.  Three file formats are read:

- ``.npy``: a 3-D array (a 2-D array is one frame).
- ``.tif`` / ``.tiff``: a multi-page TIFF, one page per frame (needs ``tifffile``, in the
  optional extra ``imaging``).
- ``.seq`` with its ``.log`` beside it (DynamiX): the ``.seq`` is headerless unsigned 16-bit
  little-endian pixels, frame after frame; the ``.log`` is JSON with
  ``detector.image_size.height`` (rows) and ``.width`` (columns), ``detector.frames`` (one
  entry per frame) and ``detector.rotate`` (quarter turns clockwise to apply).  This layout
  is the one PynamiX's reader assumes; it was checked against that reader's source only, not
  against a file from the detector.  Old plain-text logs are refused.
- ``.seq`` from Norpix StreamPix (recognised by its magic number ``0xFEED``, no ``.log``
  needed): a header of ``header_size`` bytes (1024, or 8192 from version 5), then one block
  of ``true_image_size`` bytes per frame, each starting with the frame's pixels (monochrome,
  8 or 16 bits little-endian, rows of ``width`` pixels) and ending with its time stamp and
  padding.  The header is little-endian: magic (uint32 at byte 0), name (24 bytes), version
  (int32 at 28), header size (int32 at 32), description (512 bytes), then from byte 548
  width, height, bit depth, real bit depth, image size in bytes, image format (100 is
  monochrome), allocated frames, origin, true image size (uint32 each) and the frame rate
  (float64 at 584).  Written from the format's published layout; the tests build such a
  file and read it back, none was from a camera.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from orientflow.errors import OrientflowError


class ImagingError(OrientflowError, ValueError):
    """An image input is unusable; the message names the input and what is wrong."""


def _as_stack(array: np.ndarray, where: str) -> np.ndarray:
    if array.ndim == 2:
        array = array[None]
    if array.ndim != 3:
        raise ImagingError(f"{where}: a stack must be (frames, rows, cols), got shape "
                           f"{array.shape}")
    if array.dtype.kind not in "fiu":
        raise ImagingError(f"{where}: pixel values must be numbers, got dtype {array.dtype}")
    return array


NORPIX_MAGIC = 0xFEED
NORPIX_MONOCHROME = 100


def _read_norpix(path: Path) -> np.ndarray:
    """The frames of a Norpix StreamPix ``.seq`` (layout in the module docstring)."""
    header = np.fromfile(path, dtype=np.uint8, count=592)
    if header.size < 592:
        raise ImagingError(f"{path}: too short for a Norpix .seq header")
    version, header_size = (int(v) for v in header[28:36].view("<i4"))
    (width, height, bit_depth, bit_depth_real, image_bytes, image_format, allocated, _origin,
     true_size) = (int(v) for v in header[548:584].view("<u4"))
    if image_format != NORPIX_MONOCHROME or bit_depth_real not in (8, 16):
        raise ImagingError(f"{path}: a Norpix .seq of image format {image_format} at "
                           f"{bit_depth_real} bits per pixel; only monochrome (format 100) "
                           "8- or 16-bit images are read")
    dtype = np.dtype("<u2" if bit_depth_real == 16 else "u1")
    if (width <= 0 or height <= 0 or image_bytes != width * height * dtype.itemsize
            or true_size < image_bytes or header_size < 592):
        raise ImagingError(f"{path}: inconsistent Norpix header (version {version}, "
                           f"{width} x {height} px, {image_bytes} bytes per image, "
                           f"{true_size} per frame, header {header_size} bytes)")
    n_frames = min(allocated, (path.stat().st_size - header_size) // true_size)
    if n_frames < 1:
        raise ImagingError(f"{path}: a Norpix .seq with no complete frame")
    blocks = np.memmap(path, dtype=np.uint8, mode="r", offset=header_size,
                       shape=(n_frames, true_size))
    return blocks[:, :image_bytes].copy().view(dtype).reshape(n_frames, height, width)


def _read_seq(path: Path) -> np.ndarray:
    with open(path, "rb") as handle:
        magic = handle.read(4)
    if len(magic) == 4 and int.from_bytes(magic, "little") == NORPIX_MAGIC:
        return _read_norpix(path)
    log_path = path.with_suffix(".log")
    if not log_path.is_file():
        raise ImagingError(f"{path}: a DynamiX .seq needs its .log beside it ({log_path.name} "
                           "is missing), and it is not a Norpix .seq (no 0xFEED header)")
    try:
        log = json.loads(log_path.read_text())
        detector = log["detector"]
        rows = int(detector["image_size"]["height"])
        cols = int(detector["image_size"]["width"])
        n_frames = len(detector["frames"])
        quarter_turns = int(detector.get("rotate", 0))
    except (ValueError, KeyError, TypeError):
        raise ImagingError(f"{log_path}: not a JSON DynamiX log with detector.image_size "
                           "and detector.frames (old plain-text logs are not read)") from None
    pixels = np.memmap(path, dtype="<u2", mode="r")
    if rows <= 0 or cols <= 0 or pixels.size != n_frames * rows * cols:
        raise ImagingError(f"{path}: holds {pixels.size} pixels but its log says {n_frames} "
                           f"frames of {rows} x {cols}")
    frames = pixels.reshape(n_frames, rows, cols)
    # The log's rotate counts clockwise quarter turns (PynamiX's rot90 over axes (2, 1)).
    return np.rot90(frames, k=quarter_turns % 4, axes=(2, 1))


def read_stack(path: str | os.PathLike) -> np.ndarray:
    """The frames of a stack file, ``(frames, rows, cols)`` float32 transmitted intensity.

    Raises:
        ImagingError: the file is missing, of an unknown kind, or not a stack.
    """
    path = Path(path)
    if not path.is_file():
        raise ImagingError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            array = np.load(path, mmap_mode="r", allow_pickle=False)
        except ValueError as error:
            raise ImagingError(f"{path}: not a readable .npy array ({error})") from None
    elif suffix in (".tif", ".tiff"):
        try:
            import tifffile
        except ImportError:
            raise ImagingError(f"{path}: reading TIFF needs tifffile; install the extra "
                               "with pip install 'orientflow[imaging]'") from None
        array = tifffile.imread(path)
    elif suffix in (".seq", ".log"):
        array = _read_seq(path.with_suffix(".seq"))
    else:
        raise ImagingError(f"{path}: unknown stack format {suffix!r}; use .npy, .tif/.tiff "
                           "or a DynamiX .seq with its .log")
    return np.ascontiguousarray(_as_stack(np.asarray(array), str(path)), dtype=np.float32)


def read_image(path: str | os.PathLike, shape: tuple[int, int], what: str) -> np.ndarray:
    """One ``(rows, cols)`` image (a dark, a flat or a mask): the mean of a stack's frames.

    Raises:
        ImagingError: the file is unreadable or its frames are not ``shape``.
    """
    image = read_stack(path).mean(axis=0)
    if image.shape != tuple(shape):
        raise ImagingError(f"{path}: the {what} is {image.shape[0]} x {image.shape[1]} but the "
                           f"radiographs are {shape[0]} x {shape[1]}")
    return image


def attenuation(frames: np.ndarray, flat: np.ndarray | None = None,
                dark: np.ndarray | None = None) -> np.ndarray:
    """The attenuation ``-log(I / I_flat)`` per pixel, ``(frames, rows, cols)`` float32.

    Args:
        frames: transmitted intensity ``(frames, rows, cols)``.
        flat: the open-beam image ``(rows, cols)``; without one, the brightest value of each
            pixel over the frames stands in (right where grains leave every pixel uncovered
            at least once, as in a flowing hopper).
        dark: the detector's dark image ``(rows, cols)``, subtracted from frames and flat.

    Counts at or below zero (after the dark) are clipped to half a count, so a pixel that
    received no photon gives a large but finite attenuation.
    """
    frames = np.asarray(frames, dtype=np.float32)
    if dark is not None:
        frames = frames - np.asarray(dark, dtype=np.float32)
    if flat is None:
        open_beam = frames.max(axis=0)
    else:
        open_beam = np.asarray(flat, dtype=np.float32)
        if dark is not None:
            open_beam = open_beam - np.asarray(dark, dtype=np.float32)
    floor = np.float32(0.5)
    return np.log(np.maximum(open_beam, floor)) - np.log(np.maximum(frames, floor))
