"""Output folders that always hold one consistent set of files.

Every command that writes (``run``, ``reproduce``, ``study``, ``sweep``) goes through
:class:`OutputFolder`:

* **containment**: files are named by the program (``timeseries.csv``, ``figures/u1.png``),
  never by user text; a name with a path separator or ``..`` is refused; symbolic links
  inside the folder are replaced, never followed;
* **atomicity**: each file is written to a temporary name in the same folder, flushed to
  disk and renamed over the old one, and ``result.json`` (the file that says a run is
  complete) is written last, so an interrupted or failed write leaves the previous file
  intact and never a truncated one;
* **one run at a time**: a lock file refuses a second command writing into the same folder;
* **no silent mixing**: a folder that holds another run's files is refused unless the
  caller passes ``force``; the files of the same command on the same scenario (a run made
  again) are replaced. Either way the old files are removed first, so figures of an
  earlier run never sit beside the data of a new one.

Disk-full and permission errors become one-line :class:`~labc.errors.OutputError`.
"""

from __future__ import annotations

import errno
import json
import os
import re
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from labc.errors import OutputError, ScenarioError

LOCK_FILE = ".labc.lock"
OWNER_FILE = ".labc-owner"
#: Files and folders a labc command writes; a folder holding any of them holds a run.
RUN_MARKERS = ("result.json", "timeseries.csv", "report.md", "study.json", "runs.csv", "sweep.nc", "timeseries.nc",
               "robustness.json", "timeseries.mat", "compare.json", "compare.csv", "compare.md", "claims.json",
               "claims.md")
#: Files a labc command may add to a run's folder (``labc animate``); removed with the run's files.
RUN_EXTRAS = ("animation.gif", "animation.mp4")
_SAFE_NAME = re.compile(r"[^A-Za-z0-9._+-]+")


def safe_folder_name(name: str, fallback: str = "run") -> str:
    """A scenario name made into one folder name: no separators, no ``..``, no leading dot, at most 80 characters."""
    text = _SAFE_NAME.sub("-", str(name)).strip("-.")
    text = re.sub(r"\.{2,}", ".", text)[:80].strip("-.")
    return text or fallback


def _describe_os_error(exc: OSError) -> str:
    if exc.errno == errno.ENOSPC:
        return "the disk is full"
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return "permission denied (or a read-only file system)"
    if exc.errno == errno.EISDIR:
        return "a folder is in the way"
    if exc.errno == errno.ENOTDIR:
        return "a file is in the way of a folder"
    return exc.strerror or str(exc)


class OutputFolder:
    """A folder being written by one labc command (use as a context manager).

    Parameters
    ----------
    path : str or Path
        The folder (created with its parents).
    force : bool
        Replace another run's files instead of refusing.
    option : str
        How the user named the folder, for messages (``"--out labc-out/x"``).
    owner : str
        What is writing (``"run paper-tracking"``): the same owner may replace its own files.
    """

    def __init__(self, path: str | Path, force: bool = False, option: str | None = None, owner: str = "") -> None:
        self.path = Path(path)
        self.force = force
        self.owner = owner
        self.replaced = False
        self.option = option or f"--out {self.path}"
        self.written: list[Path] = []
        self._lock: Path | None = None

    # -- lifecycle ---------------------------------------------------------------------
    def __enter__(self) -> "OutputFolder":
        # The folders this command makes (the output folder and any missing parents), innermost first.
        self._created = []
        probe = self.path.absolute()
        while not probe.exists() and probe != probe.parent:
            self._created.append(probe)
            probe = probe.parent
        try:
            if self.path.is_symlink():
                raise ScenarioError(f"{self.option}: is a symbolic link; give a real folder")
            if self.path.exists() and not self.path.is_dir():
                raise ScenarioError(f"{self.option}: is a file, not a folder; choose another --out")
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{self.option}: cannot create the folder ({_describe_os_error(exc)}); "
                              "choose a writable path") from None
        self._acquire_lock()
        try:
            self._check_previous_run()
        except BaseException:
            self._release_lock()
            raise
        return self

    def __exit__(self, exc_type: Any, *rest: Any) -> None:
        try:
            if self.owner and self.written:
                (self.path / OWNER_FILE).write_text(self.owner + "\n", encoding="utf-8")
        except OSError:
            pass
        finally:
            self._release_lock()
            if not self.written:
                for folder in getattr(self, "_created", []):  # folders this command made and left empty go
                    try:
                        folder.rmdir()
                    except OSError:
                        break

    def _acquire_lock(self) -> None:
        lock = self.path / LOCK_FILE
        for _ in range(2):
            try:
                fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                if _stale(lock):
                    try:
                        lock.unlink()
                    except OSError:
                        pass
                    continue
                raise OutputError(f"{self.option}: another labc command is writing into this folder (lock file "
                                  f"{lock.name}, {_lock_owner(lock)}); wait for it, or choose another --out") from None
            except OSError as exc:
                raise OutputError(f"{self.option}: cannot write into the folder ({_describe_os_error(exc)}); "
                                  "choose a writable path") from None
            with os.fdopen(fd, "w") as fh:
                fh.write(f"{os.getpid()}\n")
            self._lock = lock
            return
        raise OutputError(f"{self.option}: cannot take the lock {lock.name}; remove it if no labc command is running")

    def _release_lock(self) -> None:
        if self._lock is not None:
            try:
                self._lock.unlink()
            except OSError:
                pass
            self._lock = None

    def _check_previous_run(self) -> None:
        present = [m for m in RUN_MARKERS if os.path.lexists(self.path / m)]
        if not present:
            return
        try:
            previous_owner = (self.path / OWNER_FILE).read_text(encoding="utf-8").strip()
        except OSError:
            previous_owner = None
        same = bool(self.owner) and previous_owner == self.owner
        if not (self.force or same):
            what = _previous_run(self.path)
            raise ScenarioError(f"{self.option}: already holds the files of another run ({what}); add --force to "
                                "replace them, or choose another --out")
        self.remove_previous()
        self.replaced = True

    def remove_previous(self) -> None:
        """Delete the files an earlier labc command wrote here (nothing else)."""
        for name in (*RUN_MARKERS, *RUN_EXTRAS, OWNER_FILE):
            path = self.path / name
            if path.is_symlink() or path.is_file():  # a folder of that name is not ours: left alone
                _remove(path)
        for sub in ("figures", "data"):
            folder = self.path / sub
            if folder.is_symlink():
                _remove(folder)
            elif folder.is_dir():
                for entry in folder.iterdir():
                    if entry.suffix.lower() in (".png", ".pdf", ".svg", ".csv", ".json") or entry.name.startswith(".tmp-"):
                        _remove(entry)

    # -- writing -----------------------------------------------------------------------
    def target(self, name: str) -> Path:
        """The path of ``name`` inside the folder (``"figures/u1.png"``); refuses anything that leaves it."""
        parts = Path(name).parts
        if not parts or Path(name).is_absolute() or any(p in ("..", "") or p.startswith("/") for p in parts):
            raise OutputError(f"{name!r}: not a file name inside the output folder")
        folder = self.path
        for part in parts[:-1]:
            folder = folder / part
            if folder.is_symlink():
                _remove(folder)
            try:
                folder.mkdir(exist_ok=True)
            except OSError as exc:
                raise OutputError(f"{self.option}: cannot create {folder} ({_describe_os_error(exc)})") from None
        return folder / parts[-1]

    def write(self, name: str, writer: Callable[[Path], Any]) -> Path:
        """Write one file atomically: ``writer(temporary_path)`` fills it, then it is renamed to ``name``."""
        final = self.target(name)
        if final.is_dir() and not final.is_symlink():
            raise OutputError(f"{self.option}: {name} is a folder; remove it or choose another --out")
        fd, tmp_name = tempfile.mkstemp(prefix=".tmp-", suffix=final.suffix, dir=final.parent)
        os.close(fd)
        tmp = Path(tmp_name)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a result file gets the user's usual mode
        try:
            writer(tmp)
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, final)  # replaces a symbolic link itself, never its target
        except OSError as exc:
            _remove(tmp)
            raise OutputError(f"{self.option}: cannot write {name} ({_describe_os_error(exc)}); the files already "
                              "there are unchanged") from None
        except BaseException:
            _remove(tmp)
            raise
        self.written.append(final)
        return final

    def write_text(self, name: str, text: str) -> Path:
        """Write a text file atomically."""
        return self.write(name, lambda p: p.write_text(text, encoding="utf-8"))

    def write_json(self, name: str, payload: Any) -> Path:
        """Write strict JSON atomically."""
        return self.write_text(name, json.dumps(payload, indent=2, allow_nan=False, default=float) + "\n")

    def write_tree(self, draw: Callable[[Path], Iterable[Path]], last: Iterable[str] = ()) -> list[Path]:
        """Let ``draw(staging)`` write files under a staging folder, then move each into place atomically.

        Files move in sorted order, those named in ``last`` (relative paths) at the end, so
        the file that marks a complete set (``report.md``) appears only when the rest has.
        """
        staging = Path(tempfile.mkdtemp(prefix=".tmp-staging-", dir=self.path))
        out: list[Path] = []
        try:
            try:
                made = [Path(p) for p in draw(staging)]
            except OSError as exc:
                raise OutputError(f"{self.option}: cannot write ({_describe_os_error(exc)}); the files already there "
                                  "are unchanged") from None
            finals = set(last)
            made.sort(key=lambda p: (str(p.relative_to(staging)) in finals, str(p)))
            for path in made:
                rel = path.relative_to(staging)
                final = self.target(str(rel))
                if final.is_dir() and not final.is_symlink():
                    raise OutputError(f"{self.option}: {rel} is a folder; remove it or choose another --out")
                try:
                    os.replace(path, final)
                except OSError as exc:
                    raise OutputError(f"{self.option}: cannot write {rel} ({_describe_os_error(exc)})") from None
                out.append(final)
                self.written.append(final)
        finally:
            for leftover in sorted(staging.rglob("*"), reverse=True):
                _remove(leftover)
            try:
                staging.rmdir()
            except OSError:
                pass
        return out


def prune(folder: OutputFolder, subfolders: Iterable[str], keep: Iterable[Path]) -> list[Path]:
    """Remove the files under ``folder/subfolder`` that this command did not just write.

    A command that rewrites a whole tree (``labc compare``: ``runs/NAME``, ``figures/``)
    calls it after :meth:`OutputFolder.write_tree`, so that a controller or a figure of an
    earlier run of the same command does not stay beside the new ones. Symbolic links are
    removed, never followed; folders left empty go too.
    """
    kept = {Path(p).absolute() for p in keep}
    removed: list[Path] = []
    for name in subfolders:
        top = folder.path / name
        if not top.is_dir() or top.is_symlink():
            continue
        for path in sorted(top.rglob("*"), reverse=True):
            if path.is_symlink() or path.is_file():
                if path.absolute() not in kept:
                    _remove(path)
                    removed.append(path)
            elif path.is_dir():
                try:
                    path.rmdir()  # only when empty
                except OSError:
                    pass
        try:
            top.rmdir()  # only when empty
        except OSError:
            pass
    return removed


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _remove(path: Path) -> None:
    try:
        if path.is_dir() and not path.is_symlink():
            path.rmdir()
        else:
            path.unlink()
    except FileNotFoundError:
        pass
    except OSError:
        pass


def _stale(lock: Path) -> bool:
    """A lock whose process no longer runs (or that cannot be read) is stale."""
    try:
        pid = int(lock.read_text().strip() or "0")
    except (OSError, ValueError):
        return True
    if pid <= 0 or pid == os.getpid():
        return pid <= 0
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def _lock_owner(lock: Path) -> str:
    try:
        return f"process {int(lock.read_text().strip())}"
    except (OSError, ValueError):
        return "unknown process"


def _previous_run(folder: Path) -> str:
    try:
        payload = json.loads((folder / "result.json").read_text(encoding="utf-8"))
        name = payload.get("scenario", {}).get("name", "?")
        created = payload.get("metadata", {}).get("created", "?")
        return f"scenario {name!r}, made {created}"
    except (OSError, ValueError, AttributeError):
        present = [m for m in RUN_MARKERS if os.path.lexists(folder / m)]
        return ", ".join(present)
