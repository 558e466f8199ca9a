"""Content hashes of policy checkpoint folders, so rollouts say which network produced them.

A display name such as ``lerobot-act:act`` does not tell two separately
trained checkpoints apart, and neither does a path once a folder is replaced
or copied. :func:`checkpoint_sha256` hashes what a folder holds: every file,
in order of its path relative to the folder, path and bytes. It is computed
once per folder per process (a checkpoint is not rewritten while it is used).
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

_BLOCK = 1 << 20


def checkpoint_sha256(folder: str | None) -> str | None:
    """The SHA-256 of the checkpoint folder's files (paths and contents), hex; None without a checkpoint."""
    if folder is None:
        return None
    return _folder_sha256(str(Path(folder).resolve()))


@functools.lru_cache(maxsize=16)
def _folder_sha256(folder: str) -> str:
    root = Path(folder)
    if not root.is_dir():
        raise FileNotFoundError(f"{folder}: no such checkpoint folder")
    digest = hashlib.sha256()
    for path in sorted((p for p in root.rglob("*") if p.is_file()), key=lambda p: p.relative_to(root).as_posix()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(f"{path.stat().st_size}\0".encode())  # the length delimits the bytes
        with path.open("rb") as file:
            while block := file.read(_BLOCK):
                digest.update(block)
    return digest.hexdigest()
