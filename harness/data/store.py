"""RolloutStore: rollouts on disk as plain Parquet, one file per episode, appended atomically.

Layout of a store directory::

    STORE/
      failbench_store.json            {"format": "failbench.rollouts", "schema_version": 1}
      episodes/<quoted episode_id>.parquet
      quarantine/<file>.parquet       damaged episode files moved aside by ``failbench store check --repair``

Each episode file has one row per step. Columns:

* ``episode_id`` (string), ``t`` (int32, the step index);
* the episode's header repeated on every row, so that SQL needs no join:
  ``policy``, ``env``, ``task``, ``domain`` (string), ``seed`` (int64),
  ``success`` (bool), ``exec_horizon``, ``failure_onset`` (int32, nullable),
  ``failure_mode`` (string, nullable);
* per-step arrays as ``fixed_size_list<float32|float64>``: ``actions``,
  ``state_emb``, ``action_emb`` and, when present, ``obs_state``, ``latent``
  and ``sampled_chunks`` (flattened from N×H×A; the field's metadata key
  ``shape`` holds ``[N, H, A]``).

The file's key-value metadata holds ``failbench.schema_version`` and
``failbench.episode``, the :class:`EpisodeInfo` as JSON (including ``meta``),
which is what :meth:`RolloutStore.read` uses to filter without reading arrays.

DuckDB reads a store directly::

    SELECT policy, avg(success::INT) FROM (
        SELECT DISTINCT episode_id, policy, success FROM 'STORE/episodes/*.parquet') GROUP BY policy;

An append writes a hidden temporary file in ``episodes/``, syncs it, then
hard-links it to its final name (which fails if the episode already exists)
and removes the temporary. A writer killed at any point leaves either the
whole episode or no episode; readers ignore leftover temporaries.

A file damaged from outside (truncated by a full disk, overwritten) stops
reading and appending with an error naming it; :meth:`RolloutStore.check`
finds every such file and :meth:`RolloutStore.quarantine` moves them into
``quarantine/`` (never deleting them), after which the store reads and
appends again and a resumed collection records those episodes anew.
"""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from harness.atomic import atomic_write_text
from harness.data.errors import RolloutValidationError, StoreError
from harness.data.rollout import STEP_FIELDS, EpisodeInfo, Rollout
from harness.data.rolloutset import RolloutSet

SCHEMA_VERSION = 1
FORMAT_NAME = "failbench.rollouts"
MANIFEST_NAME = "failbench_store.json"
EPISODE_DIR = "episodes"
QUARANTINE_DIR = "quarantine"
#: The longest file name (bytes) the common file systems (ext4, APFS, NTFS) allow.
MAX_FILE_NAME_BYTES = 255
_SCALAR_COLUMNS: dict[str, pa.DataType] = {
    "policy": pa.string(), "env": pa.string(), "task": pa.string(), "domain": pa.string(),
    "seed": pa.int64(), "success": pa.bool_(), "exec_horizon": pa.int32(),
    "failure_mode": pa.string(), "failure_onset": pa.int32(),
}


@dataclass(frozen=True)
class DamagedEpisode:
    """An episode file that cannot be read back whole, and why."""

    path: Path
    problem: str


class RolloutStore:
    """A directory of episode Parquet files.

    ``RolloutStore(path, create=True)`` makes the directory if needed; without
    ``create`` a missing or foreign directory is an error. Within one
    ``(policy, env)`` source, per-step shapes must agree across episodes.
    """

    def __init__(self, path: str | os.PathLike[str], *, create: bool = False) -> None:
        self.path = Path(path)
        self._episode_dir = self.path / EPISODE_DIR
        manifest = self.path / MANIFEST_NAME
        if not manifest.exists():
            if not create:
                raise StoreError(f"{self.path}: not a failbench rollout store (no {MANIFEST_NAME}); "
                                 "create one with RolloutStore(path, create=True)")
            self._episode_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_text(manifest, json.dumps({"format": FORMAT_NAME, "schema_version": SCHEMA_VERSION}))
        self._check_manifest(manifest)
        self._episode_dir.mkdir(exist_ok=True)
        self._info_cache: dict[Path, tuple[int, int, EpisodeInfo]] = {}

    @staticmethod
    def _check_manifest(manifest: Path) -> None:
        try:
            data = json.loads(manifest.read_text())
        except (OSError, ValueError) as error:
            raise StoreError(f"{manifest}: unreadable store manifest: {error}") from error
        if data.get("format") != FORMAT_NAME:
            raise StoreError(f"{manifest}: format is {data.get('format')!r}, expected {FORMAT_NAME!r}")
        _check_version(data.get("schema_version"), manifest)

    def __repr__(self) -> str:
        return f"RolloutStore({str(self.path)!r})"

    def __len__(self) -> int:
        return len(self._episode_files())

    def __contains__(self, episode_id: str) -> bool:
        return self.episode_path(episode_id).exists()

    def episode_path(self, episode_id: str) -> Path:
        """The file an episode is (or would be) stored in.

        The id is percent-encoded, a leading ``.`` included (``.hidden``, ``.``, ``..``), since hidden names
        are this store's temporaries and readers skip them. An id whose file name would pass the file
        system's 255-byte limit is refused here, naming the episode, rather than by the OS on write.
        """
        name = quote(episode_id, safe="-_.")
        if name.startswith("."):
            name = "%2E" + name[1:]
        name += ".parquet"
        if len(name.encode()) > MAX_FILE_NAME_BYTES:
            raise RolloutValidationError(f"is too long to store: its file name would have {len(name.encode())} "
                                         f"bytes, at most {MAX_FILE_NAME_BYTES} are allowed; use a shorter id",
                                         episode_id=episode_id[:60] + "…", field="episode_id")
        return self._episode_dir / name

    def _episode_files(self) -> list[Path]:
        return sorted(p for p in self._episode_dir.glob("*.parquet") if not p.name.startswith("."))

    # -- writing ----------------------------------------------------------------------------
    def append(self, rollout: Rollout) -> Path:
        """Add one episode atomically and return its file.

        Raises :class:`RolloutValidationError` if the episode id is already
        stored or its shapes differ from stored episodes of the same source.
        """
        if not isinstance(rollout, Rollout):
            raise TypeError(f"append takes a Rollout, got {type(rollout).__name__}")
        final = self.episode_path(rollout.episode_id)
        if final.exists():
            raise RolloutValidationError(f"is already stored in {final}", episode_id=rollout.episode_id,
                                         field="episode_id")
        self._check_shapes_match_source(rollout.info())
        table = _to_table(rollout)
        tmp = self._episode_dir / f".{os.getpid()}.{uuid.uuid4().hex}.tmp"  # short: final may use all 255 bytes
        try:
            with open(tmp, "wb") as handle:
                pq.write_table(table, handle, compression="zstd")
                handle.flush()
                os.fsync(handle.fileno())
            try:
                os.link(tmp, final)
            except FileExistsError:
                raise RolloutValidationError(f"is already stored in {final}", episode_id=rollout.episode_id,
                                             field="episode_id") from None
        finally:
            tmp.unlink(missing_ok=True)
        _fsync_dir(self._episode_dir)
        return final

    def extend(self, rollouts: Iterable[Rollout]) -> list[Path]:
        """Append several episodes, each atomically."""
        return [self.append(rollout) for rollout in rollouts]

    def _check_shapes_match_source(self, info: EpisodeInfo) -> None:
        for other in self.infos():
            if other.policy == info.policy and other.env == info.env:
                for name in set(info.shapes) & set(other.shapes):
                    if info.shapes[name] != other.shapes[name]:
                        raise RolloutValidationError(
                            f"has per-step shape {info.shapes[name]} but stored episode {other.episode_id!r} "
                            f"of the same source ({info.policy}, {info.env}) has {other.shapes[name]}",
                            episode_id=info.episode_id, field=name)
                return

    # -- reading ------------------------------------------------------------------------------
    def infos(self) -> list[EpisodeInfo]:
        """Headers of all stored episodes, read from Parquet footers (cached by file stat)."""
        infos = []
        for path in self._episode_files():
            stat = path.stat()
            cached = self._info_cache.get(path)
            if cached is None or cached[:2] != (stat.st_mtime_ns, stat.st_size):
                try:
                    cached = (stat.st_mtime_ns, stat.st_size, _read_info(path))
                except StoreError as error:
                    raise StoreError(f"{error}; {self._repair_hint()}") from None
                self._info_cache[path] = cached
            infos.append(cached[2])
        return infos

    def _repair_hint(self) -> str:
        return (f"`failbench store check {self.path} --repair` moves every damaged episode file into "
                f"{self.path / QUARANTINE_DIR}, after which the store reads and appends again")

    # -- repair -------------------------------------------------------------------------------
    def check(self) -> list[DamagedEpisode]:
        """Every episode file that cannot be read back whole (footer, header and arrays), with its problem.

        Reads every file in full, so it takes as long as reading the store once.
        """
        damaged = []
        for path in self._episode_files():
            try:
                _read_rollout(path)
            except (StoreError, RolloutValidationError) as error:
                damaged.append(DamagedEpisode(path, str(error)))
        return damaged

    def quarantine(self, damaged: Iterable[DamagedEpisode]) -> list[Path]:
        """Move damaged episode files into ``quarantine/`` (kept, never deleted) and return where each went."""
        folder = self.path / QUARANTINE_DIR
        folder.mkdir(exist_ok=True)
        moved = []
        for episode in damaged:
            target = folder / episode.path.name
            if target.exists():  # an earlier repair moved a file of that name: keep both
                target = folder / f"{episode.path.stem}.{uuid.uuid4().hex[:8]}{episode.path.suffix}"
            os.replace(episode.path, target)
            self._info_cache.pop(episode.path, None)
            moved.append(target)
        _fsync_dir(self._episode_dir)
        return moved

    def read(self, **filters: Any) -> RolloutSet:
        """A lazily loading :class:`RolloutSet` of the episodes matching ``filters``.

        Filters are those of :meth:`RolloutSet.filter`, e.g.
        ``store.read(policy="lerobot-act", success=False)``.
        """
        everything = RolloutSet.lazy(self.infos(), self.load)
        return everything.filter(**filters) if filters else everything

    def load(self, info: EpisodeInfo | str) -> Rollout:
        """Read one episode's arrays and return the validated :class:`Rollout`."""
        episode_id = info if isinstance(info, str) else info.episode_id
        path = self.episode_path(episode_id)
        if not path.exists():
            raise StoreError(f"{self.path}: no episode {episode_id!r}")
        try:
            return _read_rollout(path)
        except StoreError as error:
            raise StoreError(f"{error}; {self._repair_hint()}") from None


def _check_version(version: Any, source: Path) -> None:
    if not isinstance(version, int) or version > SCHEMA_VERSION or version < 1:
        raise StoreError(f"{source}: schema version {version!r} is not supported by this failbench "
                         f"(it reads versions 1..{SCHEMA_VERSION}); upgrade failbench")


def _to_table(rollout: Rollout) -> pa.Table:
    length = rollout.length
    info = rollout.info()
    columns: dict[str, pa.Array] = {
        "episode_id": pa.array([rollout.episode_id] * length, pa.string()),
        "t": pa.array(np.arange(length, dtype=np.int32)),
    }
    for name, dtype in _SCALAR_COLUMNS.items():
        columns[name] = pa.array([getattr(rollout, name)] * length, dtype)
    fields = [pa.field(name, array.type) for name, array in columns.items()]
    for name in rollout.present_fields():
        values = getattr(rollout, name)
        flat = np.ascontiguousarray(values.reshape(length, -1))
        array = pa.FixedSizeListArray.from_arrays(pa.array(flat.ravel()), flat.shape[1])
        columns[name] = array
        fields.append(pa.field(name, array.type, metadata={"shape": json.dumps(list(values.shape[1:]))}))
    try:
        header_json = json.dumps(info.to_json())
    except TypeError as error:
        raise RolloutValidationError(f"is not JSON-serialisable: {error}", episode_id=rollout.episode_id,
                                     field="meta") from None
    metadata = {"failbench.schema_version": str(SCHEMA_VERSION), "failbench.episode": header_json}
    return pa.Table.from_arrays(list(columns.values()), schema=pa.schema(fields, metadata=metadata))


def _episode_metadata(path: Path, metadata: dict[bytes, bytes] | None) -> EpisodeInfo:
    metadata = metadata or {}
    if b"failbench.episode" not in metadata:
        raise StoreError(f"{path}: not a failbench episode file (no failbench.episode metadata)")
    _check_version(int(metadata.get(b"failbench.schema_version", b"0")), path)
    try:
        return EpisodeInfo.from_json(json.loads(metadata[b"failbench.episode"]))
    except (ValueError, TypeError, KeyError) as error:
        raise StoreError(f"{path}: corrupt failbench.episode metadata: {error}") from error


def _read_info(path: Path) -> EpisodeInfo:
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowException) as error:
        raise StoreError(f"{path}: unreadable Parquet file: {error}") from error
    return _episode_metadata(path, schema.metadata)


def _read_rollout(path: Path) -> Rollout:
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as error:
        raise StoreError(f"{path}: unreadable Parquet file: {error}") from error
    info = _episode_metadata(path, table.schema.metadata)
    if table.num_rows != info.length:
        raise RolloutValidationError(f"has {table.num_rows} rows but its header says {info.length} steps",
                                     episode_id=info.episode_id, field="t", source=str(path))
    arrays = {}
    for name in STEP_FIELDS:
        if name not in info.shapes:
            continue
        if name not in table.column_names:
            raise RolloutValidationError("is listed in the header but has no column", episode_id=info.episode_id,
                                         field=name, source=str(path))
        flat = table.column(name).combine_chunks()
        values = flat.flatten().to_numpy(zero_copy_only=False)
        arrays[name] = values.reshape((info.length, *info.shapes[name]))
    header = {key: value for key, value in info.to_json().items() if key not in ("length", "shapes")}
    try:
        return Rollout(**header, **arrays)
    except RolloutValidationError as error:
        raise error.with_source(str(path)) from None


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)

