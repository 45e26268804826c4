"""Where an RL sweep keeps its trial folders: in the driver's run folder, or in shared storage.

Unset (``RESKILL_RL_STORAGE``, the default), every trial works in its folder under
``runs/rl/<task>/trials/<method>/seed-<n>/``, which only works where every Ray node sees the
driver's checkout (one machine, or a shared file system mounted at the same path).

Set to a ``pyarrow.fs`` URI (``s3://bucket/prefix``, ``gs://bucket/prefix``, ``hdfs://...``) or an
absolute path (an NFS mount every node has), every trial's folder lives in the storage at
``<storage>/rl/<task>/trials/<method>/seed-<n>/`` and the trial process works in a scratch folder
on whichever node Tune placed it:

- at start it pulls its folder (its last checkpoint) into the scratch folder and resumes from it;
- after each checkpoint it pushes the checkpoint's files under a new name, then the pointer file
  that names them, then deletes the older ones: a kill at any point leaves a whole checkpoint;
- when finished it pushes its policy and video, and its result last (the result marks it
  finished, as in a local folder).

The driver reads fingerprints and results from the storage, clears trials whose fingerprint
changed there, and mirrors every finished trial's folder into the run folder, so the DVC outputs
(``runs/``, ``results/``, ``models/rl/``, the videos) are the same as a local run's.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path

import pyarrow.fs as pafs

from pipeline.rl.sweep.trial_files import (
    CHECKPOINT_DIR,
    POLICY_DIR,
    RESULT_FILE,
    TRIAL_FILE,
    VIDEO_NAME,
    trial_dir,
)

STORAGE_ENV = "RESKILL_RL_STORAGE"
"""The environment variable that names the storage (a deployment setting, like ``RAY_ADDRESS``:
where the trials keep their files does not change what they compute)."""
CHECKPOINT_POINTER = "checkpoint.json"
"""In a stored trial folder: ``{"dir": ...}``, the folder beside it that holds the last whole
checkpoint (object stores cannot rename a folder, so the pointer is what is swapped)."""
STORED_CHECKPOINT_PREFIX = "checkpoint-"


class StorageError(ValueError):
    """``RESKILL_RL_STORAGE`` names no usable file system."""


def storage_uri(environ=os.environ) -> str | None:
    """The storage from ``RESKILL_RL_STORAGE``: ``None`` when unset or empty; checked (a URI
    ``pyarrow.fs`` knows, or an absolute path) before any trial starts."""
    value = environ.get(STORAGE_ENV, "").strip()
    if not value:
        return None
    if "://" not in value and not os.path.isabs(value):
        raise StorageError(f"{STORAGE_ENV}={value!r}: a relative path; give an absolute path (a "
                           "mount every node has) or a URI such as s3://bucket/prefix")
    try:
        pafs.FileSystem.from_uri(value)
    except (ValueError, OSError, NotImplementedError) as err:  # pyarrow's Arrow* errors
        raise StorageError(f"{STORAGE_ENV}={value!r}: not a file system pyarrow can open "
                           f"({err}); allowed: an absolute path, file://, s3://, gs://, "
                           "hdfs://") from None
    return value.rstrip("/")


def task_storage(uri: str, task: str) -> str:
    """The storage folder of ``task``'s trials."""
    return f"{uri}/rl/{task}/trials"


@dataclass(frozen=True)
class TrialStore:
    """One trial's folder: ``local``, its folder in the driver's run folder; ``remote``, its
    folder in the storage (``None``: the trial works in ``local`` itself). Plain strings, so it
    travels to the trial process in the trial's plan."""

    local: str
    remote: str | None = None

    @classmethod
    def of(cls, run_dir: Path, storage: str | None, task: str, method: str,
           seed: int) -> TrialStore:
        local = trial_dir(run_dir, method, seed)
        if storage is None:
            return cls(str(local))
        return cls(str(local), f"{task_storage(storage, task)}/{method}/seed-{seed}")

    # -- what the driver asks -------------------------------------------------------------------

    def read_json(self, name: str) -> dict | None:
        """A JSON file of the trial's folder (``None`` if it has none)."""
        if self.remote is None:
            path = Path(self.local) / name
            return json.loads(path.read_text()) if path.exists() else None
        fs, root = self._fs()
        if fs.get_file_info(f"{root}/{name}").type != pafs.FileType.File:
            return None
        with fs.open_input_stream(f"{root}/{name}") as stream:
            return json.loads(stream.read().decode())

    def has_checkpoint(self) -> bool:
        """Whether the trial's folder holds a checkpoint its next run resumes from."""
        if self.remote is None:
            return (Path(self.local) / CHECKPOINT_DIR).is_dir()
        return self.read_json(CHECKPOINT_POINTER) is not None

    def exists(self) -> bool:
        if self.remote is None:
            return Path(self.local).exists()
        fs, root = self._fs()
        return fs.get_file_info(root).type == pafs.FileType.Directory

    def clear(self) -> None:
        """Delete the trial's folder (and its local mirror)."""
        shutil.rmtree(self.local, ignore_errors=True)
        if self.remote is not None and self.exists():
            fs, root = self._fs()
            fs.delete_dir(root)

    def mirror_holds(self, fingerprint: str) -> bool:
        """Whether the run folder holds this trial finished while the storage has nothing of it
        (a sweep run locally, then on a cluster): it counts as finished, nothing is retrained."""
        return self.remote is not None and not self.exists() and self.local_holds(fingerprint)

    def local_holds(self, fingerprint: str) -> bool:
        """Whether the run folder holds the trial ``fingerprint``, finished."""
        local = Path(self.local)
        stamp = local / TRIAL_FILE
        return ((local / RESULT_FILE).exists() and stamp.exists()
                and json.loads(stamp.read_text())["fingerprint"] == fingerprint)

    def mirror(self) -> None:
        """Copy the stored folder into ``local`` (the driver's run folder), laid out as a local
        trial's: its last checkpoint as ``checkpoint/``. Nothing to do without storage."""
        if self.remote is not None:
            shutil.rmtree(self.local, ignore_errors=True)
            self.pull_into(Path(self.local))

    # -- what the trial process does ------------------------------------------------------------

    def open_workdir(self, scratch_parent: Path | None = None) -> Path:
        """The folder the trial works in: ``local`` itself, or a new scratch folder on this node
        (in ``scratch_parent``, say the Tune trial's working dir, which goes with the node's Ray
        session; default the system temp dir) holding what the storage has of the trial (its
        fingerprint, its last checkpoint)."""
        if self.remote is None:
            Path(self.local).mkdir(parents=True, exist_ok=True)
            return Path(self.local)
        if scratch_parent is not None:
            Path(scratch_parent).mkdir(parents=True, exist_ok=True)
        scratch = Path(tempfile.mkdtemp(prefix=f"reskill-{Path(self.local).parent.name}-"
                                               f"{Path(self.local).name}-", dir=scratch_parent))
        self.pull_into(scratch)
        return scratch

    def close_workdir(self, workdir: Path) -> None:
        if self.remote is not None:
            shutil.rmtree(workdir, ignore_errors=True)

    def push_files(self, workdir: Path, *names: str) -> None:
        """Copy files or folders of the work folder to the storage, in order (a folder replaces
        the stored one); missing names are skipped."""
        if self.remote is None:
            return
        fs, root = self._fs()
        fs.create_dir(root, recursive=True)
        local = pafs.LocalFileSystem()
        for name in names:
            source = workdir / name
            if source.is_dir():
                if fs.get_file_info(f"{root}/{name}").type == pafs.FileType.Directory:
                    fs.delete_dir(f"{root}/{name}")
                _copy_dir(local, str(source), fs, f"{root}/{name}")
            elif source.is_file():
                self._write_atomic(fs, f"{root}/{name}", source.read_bytes())

    def push_checkpoint(self, workdir: Path, iteration: int) -> None:
        """The work folder's ``checkpoint/`` to the storage: files under a new name, then the
        pointer, then the older checkpoints deleted."""
        if self.remote is None:
            return
        fs, root = self._fs()
        name = f"{STORED_CHECKPOINT_PREFIX}{iteration:06d}-{uuid.uuid4().hex[:8]}"
        fs.create_dir(root, recursive=True)
        _copy_dir(pafs.LocalFileSystem(), str(workdir / CHECKPOINT_DIR), fs, f"{root}/{name}")
        self._write_atomic(fs, f"{root}/{CHECKPOINT_POINTER}", json.dumps({"dir": name}).encode())
        for info in fs.get_file_info(pafs.FileSelector(root)):
            if (info.type == pafs.FileType.Directory and info.base_name != name
                    and info.base_name.startswith(STORED_CHECKPOINT_PREFIX)):
                fs.delete_dir(info.path)

    def push_finished(self, workdir: Path) -> None:
        """The final policy and video, then the result (which marks the trial finished), then
        the checkpoint goes (``drop_checkpoint``)."""
        self.push_files(workdir, POLICY_DIR, VIDEO_NAME, RESULT_FILE)
        self.drop_checkpoint(workdir)

    def drop_checkpoint(self, workdir: Path) -> None:
        """Delete a finished trial's checkpoint, here and in the storage: nothing resumes a
        finished trial (a changed fingerprint trains it from scratch), and RLlib's checkpoint is
        most of the folder's bytes (its pickled config carries the skill model), which would
        otherwise fill DVC's cache and remote."""
        shutil.rmtree(workdir / CHECKPOINT_DIR, ignore_errors=True)
        if self.remote is None:
            return
        fs, root = self._fs()
        if fs.get_file_info(f"{root}/{CHECKPOINT_POINTER}").type == pafs.FileType.File:
            fs.delete_file(f"{root}/{CHECKPOINT_POINTER}")
        for info in fs.get_file_info(pafs.FileSelector(root)):
            if (info.type == pafs.FileType.Directory
                    and info.base_name.startswith(STORED_CHECKPOINT_PREFIX)):
                fs.delete_dir(info.path)

    # -- the layout -----------------------------------------------------------------------------

    def pull_into(self, folder: Path) -> None:
        """The stored trial folder into ``folder``, its pointed-to checkpoint as ``checkpoint/``."""
        fs, root = self._fs()
        folder.mkdir(parents=True, exist_ok=True)
        if fs.get_file_info(root).type != pafs.FileType.Directory:
            return
        local = pafs.LocalFileSystem()
        pointer = self.read_json(CHECKPOINT_POINTER)
        if pointer is not None:
            _copy_dir(fs, f"{root}/{pointer['dir']}", local, str(folder / CHECKPOINT_DIR))
        for name in (TRIAL_FILE, RESULT_FILE, VIDEO_NAME, POLICY_DIR):
            kind = fs.get_file_info(f"{root}/{name}").type
            if kind == pafs.FileType.Directory:
                _copy_dir(fs, f"{root}/{name}", local, str(folder / name))
            elif kind == pafs.FileType.File:
                with fs.open_input_stream(f"{root}/{name}") as stream:
                    (folder / name).write_bytes(stream.read())

    def _fs(self) -> tuple[pafs.FileSystem, str]:
        return pafs.FileSystem.from_uri(self.remote)

    @staticmethod
    def _write_atomic(fs: pafs.FileSystem, path: str, data: bytes) -> None:
        """Written beside, then moved over (a rename on a local or NFS path; an object store's
        new object appears whole either way)."""
        staging = f"{path}.tmp-{uuid.uuid4().hex[:8]}"
        with fs.open_output_stream(staging) as stream:
            stream.write(data)
        fs.move(staging, path)


def _copy_dir(source_fs: pafs.FileSystem, source: str, target_fs: pafs.FileSystem,
              target: str) -> None:
    target_fs.create_dir(target, recursive=True)
    pafs.copy_files(source, target, source_filesystem=source_fs, destination_filesystem=target_fs)


def store_of(planned: dict) -> TrialStore:
    """The store of a trial of ``pipeline.rl.sweep.run.plan_trials``."""
    return TrialStore(planned["dir"], planned.get("storage"))


def mirror_trial(planned: dict) -> None:
    """A finished trial's stored folder into the driver's run folder, unless the mirror there is
    already that trial's (same fingerprint, result present)."""
    store = store_of(planned)
    if store.remote is not None and not store.local_holds(planned["fingerprint"]):
        store.mirror()
