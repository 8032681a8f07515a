"""The SITL's ground-truth samples (one per LOCAL_POSITION_NED published on the offboard link),
kept in memory or streamed to disk, and written as ``truth.npz``.

``TruthRecorder()`` keeps every sample in memory (the sans-I/O server's default, for tests
and short runs). ``TruthRecorder(path)`` streams: samples go to per-field buffers of at most
``chunk`` samples, which are appended to raw files in ``<path>.parts/`` as they fill; at
``close()`` the npz is assembled from those files, one field at a time and in chunks, so an
hour of flight never sits in memory. Either way ``truth.npz`` holds the same arrays:

    t_s (N,) float64, time_boot_ms (N,) int64, pos_ned_m (N, 3), vel_ned_m_s (N, 3),
    q_ned_frd (N, 4) float64, armed (N,) bool, nav_state (N,) int64

(np.savez's layout: an uncompressed zip of .npy files; ``np.load`` reads both alike).

A SITL that dies without closing (SIGKILL, a crash, the power) leaves ``truth.npz.parts/``
(every field's samples up to the last whole chunk written, ``CHUNK_SAMPLES``: one second at
100 Hz) and no ``truth.npz``. ``plant-sitl recover-truth DIR`` (:func:`recover`) assembles
``DIR/truth.npz`` from them: each field cut to the samples all fields hold whole, so a
chunk torn by the kill is dropped, never misaligned. The npz is written to a temporary
name and renamed, so a ``truth.npz`` that exists is whole.
"""

from __future__ import annotations

import os
import shutil
import zipfile
from array import array
from pathlib import Path
from typing import Optional

import numpy as np

# name, array typecode, numpy dtype, values per sample
FIELDS = (("t_s", "d", np.float64, 1), ("time_boot_ms", "q", np.int64, 1),
          ("pos_ned_m", "d", np.float64, 3), ("vel_ned_m_s", "d", np.float64, 3),
          ("q_ned_frd", "d", np.float64, 4), ("armed", "b", np.bool_, 1),
          ("nav_state", "q", np.int64, 1))
CHUNK_SAMPLES = 100
COPY_BYTES = 1 << 20


class TruthRecorder:
    def __init__(self, path: Optional[Path] = None, chunk: int = CHUNK_SAMPLES):
        self.path = Path(path) if path is not None else None
        self.chunk = int(chunk)
        self.n = 0
        self._buf = {name: array(tc) for name, tc, _, _ in FIELDS}
        self._parts: Optional[Path] = None
        if self.path is not None:
            self._parts = self.path.with_name(self.path.name + ".parts")
            if self._parts.exists():
                shutil.rmtree(self._parts)
            self._parts.mkdir(parents=True)
        self._pending = 0
        self.closed = False

    def append(self, t_s: float, time_boot_ms: int, pos_ned_m, vel_ned_m_s, q_ned_frd,
               armed: bool, nav_state: int) -> None:
        b = self._buf
        b["t_s"].append(t_s)
        b["time_boot_ms"].append(time_boot_ms)
        b["pos_ned_m"].extend(pos_ned_m)
        b["vel_ned_m_s"].extend(vel_ned_m_s)
        b["q_ned_frd"].extend(q_ned_frd)
        b["armed"].append(1 if armed else 0)
        b["nav_state"].append(nav_state)
        self.n += 1
        self._pending += 1
        if self._parts is not None and self._pending >= self.chunk:
            self.flush()

    def flush(self) -> None:
        if self._parts is None or not self._pending:
            return
        for name, tc, _, _ in FIELDS:
            with open(self._parts / name, "ab") as f:
                self._buf[name].tofile(f)
            self._buf[name] = array(tc)
        self._pending = 0

    def arrays(self) -> dict:
        """The in-memory samples as the npz's arrays (in-memory recorders only)."""
        if self._parts is not None:
            raise ValueError("a streaming TruthRecorder keeps no samples in memory; read its npz")
        return {name: np.frombuffer(self._buf[name], dtype=dt).reshape((-1, k) if k > 1 else (-1,))
                .astype(dt) for name, _, dt, k in FIELDS}

    def write_npz(self, path: Path) -> None:
        """truth.npz: from memory, or (streaming) assembled from the parts, chunk by chunk."""
        path = Path(path)
        if self._parts is None:
            np.savez(path, **self.arrays())
            return
        self.flush()
        assemble_npz(self._parts, path, self.n)

    def close(self) -> None:
        """Write the npz (streaming recorders) and remove the parts. Once only."""
        if self.closed:
            return
        self.closed = True
        if self.path is not None:
            self.write_npz(self.path)
        if self._parts is not None and self._parts.exists():
            shutil.rmtree(self._parts)


def _sample_bytes(typecode: str, k: int) -> int:
    return array(typecode).itemsize * k


def assemble_npz(parts: Path, path: Path, n: int) -> None:
    """truth.npz from a parts directory: the first ``n`` samples of every field, copied in
    blocks; written to ``path``'s temporary sibling, then renamed over ``path``."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, tc, dt, k in FIELDS:
            shape = (n, k) if k > 1 else (n,)
            part = Path(parts) / name
            left = n * _sample_bytes(tc, k)
            with zf.open(name + ".npy", "w", force_zip64=True) as out:
                # the header np.save writes for this dtype and shape
                np.lib.format.write_array_header_1_0(
                    out, {"descr": np.lib.format.dtype_to_descr(np.dtype(dt)),
                          "fortran_order": False, "shape": shape})
                if part.exists():
                    with open(part, "rb") as f:
                        while left > 0:
                            blk = f.read(min(COPY_BYTES, left))
                            if not blk:
                                break
                            left -= len(blk)
                            # the array typecode is numpy's too (signed char 0/1 -> bool)
                            out.write(np.frombuffer(blk, dtype=tc).astype(dt).tobytes())
            if left > 0:
                raise ValueError(f"{part}: {left} bytes short of {n} samples")
    os.replace(tmp, path)


def whole_samples(parts: Path) -> int:
    """How many samples every field of a parts directory holds whole."""
    counts = []
    for name, tc, _, k in FIELDS:
        p = Path(parts) / name
        counts.append(p.stat().st_size // _sample_bytes(tc, k) if p.exists() else 0)
    return min(counts)


def recover(log_dir: Path) -> int:
    """``plant-sitl recover-truth DIR``: assemble DIR/truth.npz from the
    DIR/truth.npz.parts/ a killed SITL left, then remove the parts; returns the samples
    recovered. Raises FileNotFoundError when there are no parts."""
    log_dir = Path(log_dir)
    parts = log_dir / "truth.npz.parts"
    if not parts.is_dir():
        raise FileNotFoundError(f"{parts}: no such directory (nothing to recover)")
    n = whole_samples(parts)
    assemble_npz(parts, log_dir / "truth.npz", n)
    shutil.rmtree(parts)
    return n
