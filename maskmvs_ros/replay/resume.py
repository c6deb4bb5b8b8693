"""A replay's partial folder ``OUT.partial``: the bag being built, a lock and a frame journal.

While ``maskmvs replay ... --out OUT`` runs, everything lives in
``OUT.partial/``:

* ``OUT/`` the bag being written (:class:`~maskmvs_ros.bag.BagWriter` with
  ``partial_dir``; its mcap chunks reach the disk as they complete);
* ``journal/header.json`` what decides the output: the input (resolved path,
  bytes, mtime), every parameter and the topic options;
* ``journal/NNNNNNNN.npz`` one file per inferred frame (NNNNNNNN = the
  image's index in the bag), written atomically after its inference: the
  estimator's depth, inverse depth and confidence (network resolution),
  its K (px), the planes used (m) and the inference time (s);
* ``lock`` an ``flock`` held by the running replay (the kernel drops it when
  the process dies, however it dies).

A successful (or Ctrl-C) commit renames ``OUT.partial/OUT`` to ``OUT`` and
removes the folder. A killed replay leaves it; then the next run to ``OUT``:

* with ``resume`` re-reads the input from the start, takes each journaled
  frame's estimate instead of inferring it (the same state changes, see
  :meth:`maskmvs_ros.pipeline.DepthPipeline.restore`), infers the rest and
  rebuilds the bag, so bag and metrics are byte-identical to an
  uninterrupted run; a journal written with other settings is refused;
* with ``overwrite`` removes it and starts over;
* otherwise stops with a BagError that says how many frames it holds
  (one that holds no frame yet is simply replaced).

A folder locked by a live replay is never touched.
"""

from __future__ import annotations

import fcntl
import io
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from maskmvs_ros.core.estimator import DepthResult
from maskmvs_ros.errors import BagError

__all__ = ["PartialReplay", "input_identity", "partial_dir"]

_FORMAT = 1
_ARRAYS = ("depth_hw", "inv_depth_hw", "confidence_hw", "K_33", "planes_m")


def partial_dir(output: Path) -> Path:
    """``OUT.partial`` next to ``OUT``."""
    return output.with_name(output.name + ".partial")


def input_identity(path: Path) -> dict[str, Any]:
    """Resolved path, total bytes and newest mtime (ns) of an input bag file or folder."""
    path = Path(path).resolve()
    files = [p for p in path.rglob("*") if p.is_file()] if path.is_dir() else [path]
    stats = [p.stat() for p in files]
    return {
        "path": str(path),
        "bytes": sum(s.st_size for s in stats),
        "mtime_ns": max((s.st_mtime_ns for s in stats), default=0),
    }


class PartialReplay:
    """The partial folder of one replay run; see the module docstring.

    Args:
        output: the final bag folder ``OUT``.
        header: JSON-able settings that decide the output (input identity,
            parameters, options); a resumed journal must have the same.
        resume: continue a journal left by a killed run.
        overwrite: remove a left-over folder instead of refusing.
    """

    def __init__(self, output: Path, header: dict[str, Any], *, resume: bool, overwrite: bool) -> None:
        self.output = Path(output)
        self.folder = partial_dir(self.output)
        self.journal = self.folder / "journal"
        self.header = json.loads(json.dumps({"format": _FORMAT, **header}, sort_keys=True, default=str))
        self.resume, self.overwrite = resume, overwrite
        self.done: set[int] = set()
        self._lock_fd: int | None = None

    def open(self) -> None:
        """Lock the folder (creating it), check or write the header; ``done`` = the journaled frames."""
        try:
            self._open()
        except BaseException:
            self.close()
            raise

    def _open(self) -> None:
        if self.folder.exists():
            self._lock()
            frames = self._journaled()
            if not frames:  # killed before its first frame: nothing to keep
                self._clear()
            elif self.resume:
                self._check_header()
                self.done = frames
            elif self.overwrite:
                self._clear()
            else:
                raise BagError(
                    f"{str(self.folder)!r} holds a replay to {str(self.output)!r} that was killed with "
                    f"{len(frames)} frames inferred; pass --resume to continue it or --overwrite to start over"
                )
        if not self.folder.exists():
            self.folder.mkdir(parents=True)
            self._lock()
        self.journal.mkdir(exist_ok=True)
        if not self.done:
            _write_atomic(self.journal / "header.json", json.dumps(self.header, indent=1, sort_keys=True).encode())
        for stale in [self.folder / self.output.name, *self.journal.glob("*.tmp")]:  # rebuilt from the journal
            if stale.is_dir():
                shutil.rmtree(stale)
            else:
                stale.unlink(missing_ok=True)

    def load(self, index: int, stamp_ns: int) -> tuple[DepthResult, float] | None:
        """The journaled estimate of image ``index`` (stamp checked) and its inference time (s), or None."""
        if index not in self.done:
            return None
        path = self._frame_path(index)
        try:
            with np.load(path, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in (*_ARRAYS, "stamp_ns", "inference_s")}
        except (OSError, KeyError, ValueError) as err:
            raise BagError(
                f"--resume: journal file {str(path)!r} is unreadable ({err}); pass --overwrite to start over"
            ) from err
        if int(arrays["stamp_ns"]) != int(stamp_ns):
            raise BagError(
                f"--resume: journal file {str(path)!r} is for stamp {int(arrays['stamp_ns'])} ns, but "
                f"image {index} of the input has stamp {stamp_ns} ns; pass --overwrite to start over"
            )
        depth = arrays["depth_hw"]
        result = DepthResult(masks_dhw=np.zeros((0, *depth.shape), np.float32), **{k: arrays[k] for k in _ARRAYS})
        return result, float(arrays["inference_s"])

    def save(self, index: int, stamp_ns: int, result: DepthResult, inference_s: float) -> None:
        """Journal the estimate of image ``index`` (atomically: a killed write leaves only a ``.tmp``)."""
        buf = io.BytesIO()
        fields = {k: getattr(result, k) for k in _ARRAYS}
        np.savez(buf, stamp_ns=np.int64(stamp_ns), inference_s=np.float64(inference_s), **fields)
        _write_atomic(self._frame_path(index), buf.getvalue())
        self.done.add(index)

    def close(self) -> None:
        """Release the lock (the folder itself goes with the bag's commit or abort)."""
        fd, self._lock_fd = self._lock_fd, None
        if fd is not None:
            os.close(fd)

    # -- internals --------------------------------------------------------------------

    def _frame_path(self, index: int) -> Path:
        return self.journal / f"{index:08d}.npz"

    def _journaled(self) -> set[int]:
        return {int(p.stem) for p in self.journal.glob("*.npz") if p.stem.isdigit()}

    def _lock(self) -> None:
        fd = os.open(self.folder / "lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise BagError(
                f"another replay is writing {str(self.output)!r} (its folder {str(self.folder)!r} is locked)"
            ) from None
        self._lock_fd = fd

    def _check_header(self) -> None:
        path = self.journal / "header.json"
        try:
            earlier = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise BagError(f"--resume: {str(path)!r} is unreadable ({err}); pass --overwrite to start over") from err
        changed = sorted(_diff(earlier, self.header))
        if changed:
            raise BagError(
                f"--resume: the replay in {str(self.folder)!r} was made with other settings "
                f"({', '.join(changed[:5])}); pass --overwrite to start over"
            )

    def _clear(self) -> None:
        for child in self.folder.iterdir():
            if child.is_dir():
                shutil.rmtree(child)
            elif child.name != "lock":
                child.unlink()


def _diff(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted keys where two JSON documents differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b)) for d in _diff(a.get(k), b.get(k), f"{prefix}{k}.")]
    return [] if a == b else [prefix.rstrip(".")]


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
