"""The ``.rrd`` recording, the ``step`` timeline and the ``world/`` entity paths."""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from types import TracebackType
from typing import TypeAlias

import rerun as rr

from skillplan.viz._checks import check_int

WORLD = "world"
STEP_TIMELINE = "step"


class Recording:
    """An ``.rrd`` recording written atomically; use it as a context manager.

    On entry a ``rr.RecordingStream`` starts streaming to a hidden temporary file
    next to ``path`` (same directory, so the final rename is atomic) and the
    ``step`` timeline is set to 0.  On a clean exit the stream is flushed and
    closed and the file renamed onto ``path``; if the block raises, the
    temporary file is deleted and a file already at ``path`` is left untouched.
    Nothing is written outside that directory and no viewer is spawned.

    Args:
        path: destination ``.rrd`` file; its directory must exist.
        application_id: the Rerun application id stored in the recording.
    """

    def __init__(self, path: str | os.PathLike[str], application_id: str = "skillplan") -> None:
        if not isinstance(application_id, str) or not application_id:
            raise ValueError(f"application_id must be a non-empty string, got {application_id!r}")
        self.path = Path(path)
        if self.path.is_dir():
            raise ValueError(f"recording path {str(self.path)!r} is a directory")
        self.application_id = application_id
        self.step: int | None = None
        self._stream: rr.RecordingStream | None = None
        self._tmp: Path | None = None
        self._used = False

    @property
    def stream(self) -> rr.RecordingStream:
        """The underlying ``rr.RecordingStream`` (only while the recording is open)."""
        if self._stream is None:
            state = "closed" if self._used else "not open"
            raise RuntimeError(
                f"recording {str(self.path)!r} is {state}; log inside `with open_recording(...)`"
            )
        return self._stream

    @property
    def is_open(self) -> bool:
        return self._stream is not None

    def set_step(self, t: int) -> None:
        """Set the ``step`` timeline for everything logged afterwards on this thread."""
        self.step = check_int("step", t)
        self.stream.set_time(STEP_TIMELINE, sequence=self.step)

    def __enter__(self) -> Recording:
        if self._used:
            raise RuntimeError("a Recording can only be opened once")
        self.path.parent.mkdir(parents=True, exist_ok=True)  # as every atomic write does
        self._used = True
        stream = rr.RecordingStream(self.application_id, recording_id=uuid.uuid4())
        if not rr.is_enabled(stream):
            raise RuntimeError(
                f"Rerun logging is disabled (RERUN environment variable); cannot write {self.path}"
            )
        # Rerun creates the file itself (mode 0666 & ~umask, like any new file).
        self._tmp = self.path.with_name(f".{self.path.name}.{uuid.uuid4().hex}.tmp")
        self._stream = stream
        try:
            stream.save(self._tmp)
            self.set_step(0)
        except BaseException:
            self._close(keep=False)
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._close(keep=exc_type is None)

    def _close(self, *, keep: bool) -> None:
        stream, tmp = self._stream, self._tmp
        self._stream = None
        self._tmp = None
        try:
            if stream is not None:
                if keep:
                    stream.flush()
                # Closes the file sink, which writes the footer (chunk manifest).
                stream.disconnect()
            if keep:
                if tmp is None or not tmp.exists():
                    raise RuntimeError(f"Rerun wrote no data to {tmp}")
                with open(tmp, "rb") as f:
                    os.fsync(f.fileno())
                os.replace(tmp, self.path)
        finally:
            if tmp is not None and tmp.exists():
                tmp.unlink()

    def __repr__(self) -> str:
        state = "open" if self.is_open else ("closed" if self._used else "new")
        return f"Recording({str(self.path)!r}, {state})"


def open_recording(path: str | os.PathLike[str], application_id: str = "skillplan") -> Recording:
    """Return a :class:`Recording` that writes ``path`` atomically when its ``with`` exits.

    Example::

        with open_recording("run.rrd") as rec:
            log_spheres(rec, "obstacles", centers, radii, static=True)
            for t in range(T):
                rec.set_step(t)
                log_scalar(rec, "cost", cost[t])
    """
    return Recording(path, application_id)


RecordingLike: TypeAlias = Recording | rr.RecordingStream


def stream_of(rec: RecordingLike) -> rr.RecordingStream:
    """The Rerun stream behind ``rec`` (a :class:`Recording` or a raw stream)."""
    if isinstance(rec, Recording):
        return rec.stream
    if isinstance(rec, rr.RecordingStream):
        return rec
    raise ValueError(f"rec must be a Recording or rerun.RecordingStream, got {type(rec).__name__}")


def set_step(rec: RecordingLike, t: int) -> None:
    """Set the ``step`` timeline on ``rec`` (a :class:`Recording` or a raw stream)."""
    if isinstance(rec, Recording):
        rec.set_step(t)
    else:
        stream_of(rec).set_time(STEP_TIMELINE, sequence=check_int("step", t))


def entity_path(path: str) -> str:
    """Map a helper's ``path`` to its Rerun entity path under ``world/``.

    ``"belief"`` and ``"/belief/"`` give ``"world/belief"``; ``"world/belief"`` is
    kept.  Empty paths and empty segments (``"a//b"``) raise ``ValueError``.
    """
    if not isinstance(path, str):
        raise ValueError(f"path must be a string, got {type(path).__name__}")
    stripped = path.strip().strip("/")
    if not stripped:
        raise ValueError("path must be a non-empty entity path")
    parts = stripped.split("/")
    if any(not p.strip() for p in parts):
        raise ValueError(f"path {path!r} has an empty segment")
    if parts[0] != WORLD:
        parts.insert(0, WORLD)
    return "/".join(parts)
