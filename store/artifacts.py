"""Artifact store: job files keyed by job id, behind a small interface.

`LocalArtifactStore` keeps one directory per job under a root shared by the API and the workers
(a volume). A remote backend (S3-compatible) would implement the same `ArtifactStore` methods;
`workdir()` is the one place where the pipeline needs real files: a remote backend would download
the job's files into a scratch directory there and upload what the stage wrote.

User strings never become path components: the directory is the canonical form of a UUID and
artifact names must match `ARTIFACT_NAME` (the pipeline's own fixed names, or the upload name the
service chose).
"""

from __future__ import annotations

import builtins
import contextlib
import dataclasses
import errno
import hashlib
import os
import re
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO, Protocol

ARTIFACT_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,47}(\.[A-Za-z0-9]{1,8})?$")
_CHUNK = 1 << 20

MEDIA_TYPES = {
    ".glb": "model/gltf-binary",
    ".gltf": "model/gltf+json",
    ".mp4": "video/mp4",
    ".webm": "video/webm",
    ".gif": "image/gif",
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".webp": "image/webp",
    ".json": "application/json",
    ".npz": "application/octet-stream",
    ".obj": "text/plain",
    ".ply": "application/octet-stream",
    ".html": "text/html",
    ".bvh": "text/plain",
}


class ArtifactNotFound(FileNotFoundError):
    """The job has no artifact of that name."""


@dataclasses.dataclass(frozen=True)
class ArtifactInfo:
    name: str
    size: int
    media_type: str
    checksum: str  # sha256 hex
    mtime: float


def media_type_for(name: str) -> str:
    return MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


def check_name(name: str) -> str:
    """Return ``name`` if it is a safe artifact name, else raise ValueError."""
    if not isinstance(name, str) or not ARTIFACT_NAME.match(name):
        raise ValueError(f"invalid artifact name {name!r}")
    return name


def job_key(job_id: uuid.UUID | str) -> str:
    """The canonical directory name of a job (raises ValueError for anything but a UUID)."""
    return str(job_id if isinstance(job_id, uuid.UUID) else uuid.UUID(str(job_id)))


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(_CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


class ArtifactStore(Protocol):
    def put(self, job_id: uuid.UUID | str, name: str, data: bytes | BinaryIO | Path) -> ArtifactInfo:
        """Store ``data`` under ``name`` atomically: readers see the old file or the whole new one."""

    def open(self, job_id: uuid.UUID | str, name: str) -> BinaryIO: ...

    def stat(self, job_id: uuid.UUID | str, name: str) -> ArtifactInfo: ...

    def exists(self, job_id: uuid.UUID | str, name: str) -> bool: ...

    def list(self, job_id: uuid.UUID | str) -> list[ArtifactInfo]: ...

    def delete(self, job_id: uuid.UUID | str, name: str | None = None) -> None:
        """Delete one artifact, or the whole job when ``name`` is None (missing is not an error)."""

    def job_ids(self) -> builtins.list[str]: ...

    def modified_at(self, job_id: uuid.UUID | str) -> float: ...

    def workdir(self, job_id: uuid.UUID | str) -> contextlib.AbstractContextManager[Path]:
        """A local directory holding the job's files while a stage runs."""


class LocalArtifactStore:
    """Directory tree ``root/<job uuid>/<name>`` on a local or shared file system."""

    def __init__(self, root: Path | str):
        self.root = Path(root).resolve()

    def job_dir(self, job_id: uuid.UUID | str) -> Path:
        return self.root / job_key(job_id)

    def path(self, job_id: uuid.UUID | str, name: str) -> Path:
        """The file of an artifact (local backend only; the API serves Range requests from it)."""
        return self.job_dir(job_id) / check_name(name)

    def put(self, job_id, name, data) -> ArtifactInfo:
        target = self.path(job_id, name)
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{name}.", suffix=".part", dir=target.parent)
        try:
            with os.fdopen(fd, "wb") as out:
                if isinstance(data, (bytes, bytearray, memoryview)):
                    out.write(data)
                elif isinstance(data, Path):
                    with open(data, "rb") as source:
                        shutil.copyfileobj(source, out, _CHUNK)
                else:
                    shutil.copyfileobj(data, out, _CHUNK)
                out.flush()
                os.fsync(out.fileno())
            os.replace(tmp_name, target)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp_name)
            raise
        return self.stat(job_id, name)

    def open(self, job_id, name) -> BinaryIO:
        try:
            return open(self.path(job_id, name), "rb")
        except FileNotFoundError:
            raise ArtifactNotFound(name) from None

    def stat(self, job_id, name) -> ArtifactInfo:
        path = self.path(job_id, name)
        try:
            st = path.stat()
        except FileNotFoundError:
            raise ArtifactNotFound(name) from None
        return ArtifactInfo(name=name, size=st.st_size, media_type=media_type_for(name),
                            checksum=sha256_file(path), mtime=st.st_mtime)

    def exists(self, job_id, name) -> bool:
        return self.path(job_id, name).is_file()

    def list(self, job_id) -> list[ArtifactInfo]:
        directory = self.job_dir(job_id)
        if not directory.is_dir():
            return []
        names = sorted(p.name for p in directory.iterdir() if p.is_file() and ARTIFACT_NAME.match(p.name))
        return [self.stat(job_id, name) for name in names]

    def delete(self, job_id, name=None) -> None:
        if name is None:
            shutil.rmtree(self.job_dir(job_id), ignore_errors=True)
            return
        with contextlib.suppress(FileNotFoundError):
            self.path(job_id, name).unlink()

    def job_ids(self) -> builtins.list[str]:
        if not self.root.is_dir():
            return []
        ids = []
        for entry in self.root.iterdir():
            with contextlib.suppress(ValueError):
                if entry.is_dir() and job_key(entry.name) == entry.name:
                    ids.append(entry.name)
        return sorted(ids)

    def modified_at(self, job_id) -> float:
        """Latest modification time (epoch seconds) of the job directory or anything in it."""
        directory = self.job_dir(job_id)
        times = [directory.stat().st_mtime] if directory.exists() else [0.0]
        times += [p.stat().st_mtime for p in directory.rglob("*")] if directory.exists() else []
        return max(times)

    @contextlib.contextmanager
    def workdir(self, job_id) -> Iterator[Path]:
        directory = self.job_dir(job_id)
        directory.mkdir(parents=True, exist_ok=True)
        yield directory


def store_from_settings(settings) -> LocalArtifactStore:
    return LocalArtifactStore(settings.artifact_root)


def is_disk_full(exc: BaseException | None) -> bool:
    """Whether ``exc`` (or an error it wraps) is the file system running out of space."""
    seen = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        if isinstance(current, OSError) and current.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        current = current.__cause__ or current.__context__
    return False
