"""A sweep directory and every path in it: the one place that knows the layout (signac's ``Job``).

::

    .lock                      held by the job that runs the sweep (``store.lock``)
    sweep.toml                 the sweep file as given (``resume`` reads it back)
    sweep.json                 manifest: every task's identity, name, parameters, estimated cost;
                               written last when the directory is created: its presence marks a
                               sweep directory
    tasks/NAME.json            run summary of a finished task (``runfile.run_summary``)
    tasks/NAME.h5              run file (``runfile.write_run``); written last: its existence marks
                               the task as finished
    checkpoints/NAME.ckpt.h5   newest checkpoint of an unfinished task (and NAME.ckpt_prev.h5)
    logs/rank<R>.log           one log per MPI rank
    results.csv, results.h5    the gathered table (``analysis.table``)
    report.md, *.csv, figures/ what ``gather`` derives (``analysis.report``)

Task names are the file stems; ``NAME`` is ``sweep.spec.Task.name``.

No link is followed inside a sweep directory (``guard``; docs/clusters.md, "Links in a sweep
directory"): a sub-directory of ``LINK_FREE`` that is a symbolic link is refused; a link among
the files of ``tasks/``, ``checkpoints/``, ``logs/`` or at ``.lock`` is moved to
``quarantine/`` unresolved, with its reason in ``quarantine/README.txt``; every later write
below the directory is confined (``store.atomic.confine``): a link found at a name about to be
written goes to quarantine the same way, and every read opens with ``O_NOFOLLOW``.
"""
import contextlib
import datetime
import io
import json
import logging
import os
import re
import stat

from . import integrity
from .atomic import (LinkRefused, confine, is_temporary, open_no_follow, open_regular,
                     release, write_text)
from .checkpoint import previous_path
from .lock import LOCK_NAME, DirectoryLock

logger = logging.getLogger(__name__)

#: What a task name may look like: ``sweep.spec.Task.name`` (label and identity). Names come
#: from ``sweep.json``, a file anyone can edit: a name with a path separator or a leading dot
#: would read or write outside the directory, so every name is checked before it makes a path.
SAFE_NAME = re.compile(r"[A-Za-z0-9_+=-][A-Za-z0-9_.+=-]{0,199}")


class SweepDirectoryError(ValueError):
    """A sweep directory whose manifest is missing, unreadable or malformed; one line."""


def check_name(name) -> str:
    """``name`` if it is a safe task name, else ``SweepDirectoryError``."""
    if not isinstance(name, str) or not SAFE_NAME.fullmatch(name) or ".." in name:
        raise SweepDirectoryError(f"unsafe task name {name!r} in the manifest (letters, digits "
                                  f"and _.+=- only, no leading dot, no '..')")
    return name

#: Sub-directories of a sweep directory that hold no nested sweep.
SUBDIRECTORIES = ("tasks", "checkpoints", "logs", "figures")
#: Sub-directories that must never be symbolic links (``guard`` refuses the directory).
LINK_FREE = ("checkpoints", "logs", "tasks", "quarantine", "figures")
#: Sub-directories whose links ``guard`` moves to quarantine (the runner's own files).
LINKS_MOVED_FROM = ("tasks", "checkpoints", "logs")


class SweepDirectory:
    """Paths, manifest and housekeeping of one sweep directory at ``path``."""

    MANIFEST = "sweep.json"
    SPEC = "sweep.toml"

    def __init__(self, path: str):
        self.path = str(path)
        self._confined = False  # whether this object holds a confinement of its path

    def __repr__(self):
        return f"SweepDirectory({self.path!r})"

    # ------------------------------------------------------------------ paths
    def file(self, *parts) -> str:
        """A path inside the directory (derived outputs: ``file("report.md")``)."""
        return os.path.join(self.path, *parts)

    @property
    def manifest_path(self) -> str:
        return self.file(self.MANIFEST)

    @property
    def spec_path(self) -> str:
        return self.file(self.SPEC)

    @property
    def figures(self) -> str:
        return self.file("figures")

    @property
    def table_csv(self) -> str:
        return self.file("results.csv")

    @property
    def table_h5(self) -> str:
        return self.file("results.h5")

    def result_path(self, name: str) -> str:
        return self.file("tasks", f"{check_name(name)}.h5")

    def summary_path(self, name: str) -> str:
        return self.file("tasks", f"{check_name(name)}.json")

    def checkpoint_path(self, name: str) -> str:
        return self.file("checkpoints", f"{check_name(name)}.ckpt.h5")

    def lock(self) -> DirectoryLock:
        """The directory's exclusive lock (``store.lock``); the directory must exist."""
        return DirectoryLock(self.path)

    def log_path(self, rank: int) -> str:
        return self.file("logs", f"rank{rank}.log")

    # ------------------------------------------------------------------ state
    def is_sweep(self) -> bool:
        """True once the manifest exists."""
        return os.path.exists(self.manifest_path)

    def verify(self, name: str) -> str | None:
        """None when the task's summary and run file are present and match their seal
        (``store.integrity``); else the reason ("missing" when neither exists)."""
        return integrity.verify(_read(self.summary_path(name), text=True),
                                _read(self.result_path(name), text=False))

    def is_finished(self, name: str) -> bool:
        """Finished means verified: a damaged or half-present task is not finished.

        Tasks finished by code before seals existed (unsealed summary, run file present) count
        as finished; ``status`` and ``gather`` call them unverified.
        """
        problem = self.verify(name)
        return problem is None or (problem.startswith("summary unsealed")
                                   and integrity.is_before_seals(
                                       _read(self.result_path(name), text=False) or b""))

    def quarantine(self, name: str, reason: str) -> list:
        """Move a damaged task's files to ``quarantine/`` (kept for inspection, never read
        again); returns the new paths. The task is then simply unfinished."""
        stamp = _stamp()
        moved = []
        for path in (self.result_path(name), self.summary_path(name)):
            if os.path.lexists(path):
                target = os.path.join(self.quarantine_folder(path),
                                      f"{os.path.basename(path)}.{stamp}")
                os.replace(path, target)
                moved.append(target)
        if moved:
            self._note_quarantine(f"{stamp} {name}: {reason}")
        return moved

    def guard(self, move_links: bool = True) -> list:
        """Refuse linked sub-directories, move planted links aside, confine later writes.

        A sub-directory of ``LINK_FREE`` that is a symbolic link is ``SweepDirectoryError``
        (one line: nothing is read or written through it). With ``move_links``, a link at
        ``.lock`` or among the files of ``LINKS_MOVED_FROM`` goes to ``quarantine/``
        (``quarantine_link``); returns the links moved (their old paths). From then on every
        write of this process below the directory follows no link (``store.atomic.confine``).
        """
        for sub in LINK_FREE:
            if os.path.islink(self.file(sub)):
                raise SweepDirectoryError(
                    f"{self.file(sub)} is a symbolic link: a sweep directory's {sub}/ must be "
                    f"a real directory (nothing is read or written through a link); replace "
                    f"it with a directory")
        if not self._confined:
            confine(self.path, on_link=self.quarantine_link)
            self._confined = True
        moved = []
        if not move_links:
            return moved
        candidates = [self.file(LOCK_NAME)]
        for sub in LINKS_MOVED_FROM:
            folder = self.file(sub)
            if os.path.isdir(folder):
                candidates += [os.path.join(folder, entry) for entry in sorted(os.listdir(folder))]
        for path in candidates:
            if os.path.islink(path):
                self.quarantine_link(path)
                moved.append(path)
            elif path == self.file(LOCK_NAME) or os.path.dirname(path) == self.file("logs"):
                if _shared(path):  # (written in place: a hard link would be written too)
                    self.quarantine_link(path)
                    moved.append(path)
        return moved

    def release(self) -> None:
        """Give back the confinement ``guard`` took (``store.atomic.release``); a no-op if this
        object holds none. Writes below the directory are confined while anyone holds one."""
        if self._confined:
            release(self.path)
            self._confined = False

    @contextlib.contextmanager
    def guarded(self, move_links: bool = True):
        """``guard(move_links)`` for a ``with`` block (its value: the links moved), released
        at the end if the block took the confinement (not if this object held it already)."""
        held = self._confined
        try:
            yield self.guard(move_links)
        finally:
            if not held:
                self.release()

    def quarantine_folder(self, moving: str) -> str:
        """``quarantine/``, made if missing: the one check before anything is moved there. A
        symbolic link, or anything else that is not a real directory, under that name is
        ``LinkRefused`` naming ``moving`` (nothing is moved through it)."""
        quarantine = self.file("quarantine")
        if os.path.islink(quarantine):
            raise LinkRefused(f"{quarantine} is a symbolic link: refusing to move {moving} "
                              f"through it")
        try:
            os.mkdir(quarantine)
        except FileExistsError:
            pass
        if os.path.islink(quarantine) or not os.path.isdir(quarantine):
            raise LinkRefused(f"{quarantine} is not a directory (a link or a file): refusing "
                              f"to move {moving} there; make it a real directory")
        return quarantine

    def quarantine_link(self, path: str) -> str:
        """Move the symbolic link ``path`` (inside the directory), or a name a hard link shares
        with another file, to ``quarantine/`` without following or writing it, say why in
        ``quarantine/README.txt`` and on the log; returns the new path."""
        stamp = _stamp()
        relative = os.path.relpath(path, self.path)
        quarantine = self.quarantine_folder(path)
        target = os.path.join(quarantine, f"{relative.replace(os.sep, '_')}.link.{stamp}")
        if os.path.islink(path):
            points_to = os.readlink(path)  # (the link's text, not resolved)
            what = f"a symbolic link (to {points_to!r})"
        else:
            what = f"a name shared by {os.lstat(path).st_nlink} hard links"
        os.replace(path, target)  # a rename moves the link itself
        reason = (f"{relative} was {what}; moved here unfollowed: nothing in a sweep directory "
                  f"is read or written through a link")
        self._note_quarantine(f"{stamp} {reason}")
        logger.warning("%s: %s", self.path, reason)
        return target

    def _note_quarantine(self, line: str) -> None:
        flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT
        readme = self.file("quarantine", "README.txt")
        if os.path.islink(readme):  # a planted README.txt goes aside too (never appended to)
            stamp = _stamp()
            os.replace(readme, self.file("quarantine", f"README.txt.link.{stamp}"))
        with os.fdopen(open_no_follow(readme, flags), "a") as handle:
            handle.write(line + "\n")

    def open_log(self, rank: int):
        """``logs/rank<R>.log`` opened for appending (text), never through a link."""
        flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT
        return os.fdopen(open_no_follow(self.log_path(rank), flags), "a", encoding="utf-8")

    def has_checkpoint(self, name: str) -> bool:
        path = self.checkpoint_path(name)
        return os.path.exists(path) or os.path.exists(previous_path(path))

    def is_skeleton(self) -> bool:
        """True for an empty directory, or what a run killed before its manifest leaves: the
        lock, empty sub-directories, the spec and temporary files (``create`` was cut short)."""
        allowed = {LOCK_NAME, "tasks", "checkpoints", "logs", self.SPEC}
        for entry in os.listdir(self.path):
            full = self.file(entry)
            if is_temporary(entry):
                continue
            if entry not in allowed:
                return False
            if os.path.isdir(full) and os.listdir(full):
                return False
        return True

    def read_manifest(self) -> dict:
        """The manifest, checked: an object whose ``tasks`` map identities to entries with a
        safe ``name`` and a ``parameters`` object. ``SweepDirectoryError`` in one line if not."""
        path = self.manifest_path
        try:
            with _open_text(path) as handle:
                manifest = json.load(handle)
        except FileNotFoundError:
            raise SweepDirectoryError(f"{self.path}: not a sweep directory (no "
                                      f"{self.MANIFEST})") from None
        except (OSError, UnicodeDecodeError, ValueError, RecursionError) as error:
            raise SweepDirectoryError(f"{path}: unreadable ({type(error).__name__}: "
                                      f"{str(error).splitlines()[0]}){self.repair_hint()}") \
                from None
        tasks = manifest.get("tasks") if isinstance(manifest, dict) else None
        if not isinstance(tasks, dict) or not tasks:
            raise SweepDirectoryError(f"{path}: damaged (no task list){self.repair_hint()}")
        for task_id, entry in tasks.items():
            if not isinstance(entry, dict) or not isinstance(entry.get("parameters"), dict):
                raise SweepDirectoryError(f"{path}: damaged entry for task "
                                          f"{task_id!r}{self.repair_hint()}")
            try:
                check_name(entry.get("name"))
            except SweepDirectoryError as error:
                raise SweepDirectoryError(f"{error}{self.repair_hint()}") from None
        return manifest

    def repair_hint(self) -> str:
        """What to do about a damaged manifest (the way out that keeps the finished tasks)."""
        return (f"; 'resume {self.path} --repair-manifest' rebuilds it from {self.SPEC} "
                f"(finished tasks are kept, the damaged one goes to quarantine/)")

    def rebuild_manifest(self, manifest: dict) -> None:
        """Replace a damaged or missing ``sweep.json`` by ``manifest`` (rebuilt from
        ``sweep.toml``: ``resume --repair-manifest``); the old one goes to ``quarantine/``."""
        if os.path.lexists(self.manifest_path):
            stamp = _stamp()
            quarantine = self.quarantine_folder(self.manifest_path)
            os.replace(self.manifest_path, os.path.join(quarantine, f"{self.MANIFEST}.{stamp}"))
            self._note_quarantine(f"{stamp} {self.MANIFEST}: replaced by one rebuilt from "
                                  f"{self.SPEC} (resume --repair-manifest)")
        write_text(self.manifest_path, json.dumps(manifest, indent=1) + "\n")

    def read_spec(self) -> str:
        with _open_text(self.spec_path) as handle:
            return handle.read()

    def read_summary(self, name: str) -> dict:
        with _open_text(self.summary_path(name)) as handle:
            return json.load(handle)

    def summary_names(self) -> list:
        """Sorted names of the tasks that have a summary (``tasks/NAME.json``) on disk."""
        folder = self.file("tasks")
        if not os.path.isdir(folder):
            return []
        return sorted(name[:-len(".json")] for name in os.listdir(folder)
                      if name.endswith(".json"))

    def read_summaries(self) -> list:
        """The summaries of ``summary_names()``, in that order."""
        return [self.read_summary(name) for name in self.summary_names()]

    def damaged(self, names) -> dict:
        """``{name: reason}`` of the tasks whose files exist but do not verify."""
        out = {}
        for name in names:
            problem = self.verify(name)
            if problem not in (None, "missing") and not self.is_finished(name):
                out[name] = problem
        return out

    # ------------------------------------------------------------------ changes
    def create(self, manifest: dict, spec_text: str) -> None:
        """Make the sub-directories; write the spec and then the manifest if there is none."""
        for sub in ("tasks", "checkpoints", "logs"):
            os.makedirs(self.file(sub), exist_ok=True)
        if not self.is_sweep():
            write_text(self.spec_path, spec_text)
            write_text(self.manifest_path, json.dumps(manifest, indent=1) + "\n")

    def compare(self, manifest: dict) -> str | None:
        """None if the directory is new or holds the tasks of ``manifest``, else the reason."""
        if not self.is_sweep():
            if os.path.isdir(self.path) and not self.is_skeleton():
                return (f"{self.path} exists, is not empty and holds no {self.MANIFEST}: "
                        f"choose another --out")
            return None
        try:
            stored = self.read_manifest()
        except (OSError, ValueError) as error:
            return f"{error}; or choose another --out"
        old, new = set(stored.get("tasks", {})), set(manifest["tasks"])
        if old == new:
            return None
        names_old = {k: v["name"] for k, v in stored["tasks"].items()}
        names_new = {k: v["name"] for k, v in manifest["tasks"].items()}
        added = sorted(names_new[k] for k in new - old)
        removed = sorted(names_old[k] for k in old - new)

        def few(names):
            return ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3
                                           else "")

        parts = []
        if added:
            parts.append(f"{len(added)} task(s) not in it ({few(added)})")
        if removed:
            parts.append(f"{len(removed)} of its task(s) missing ({few(removed)})")
        return (f"{self.path} holds a different sweep (from {stored.get('source')}): this sweep "
                f"has " + "; ".join(parts)
                + ". Use another --out, or 'resume' to continue the stored one")

    def clean(self, names) -> int:
        """Remove what a killed run can leave behind; returns how many files went.

        Temporary files of interrupted atomic writes, and checkpoints of tasks that finished (a
        kill between writing the result and deleting both checkpoints). Call it before any rank
        starts writing.
        """
        removed = 0
        for sub in ("", "tasks", "checkpoints"):
            folder = self.file(sub) if sub else self.path
            for entry in os.listdir(folder) if os.path.isdir(folder) else ():
                if is_temporary(entry):
                    os.remove(os.path.join(folder, entry))
                    removed += 1
        for name in names:
            if self.is_finished(name):
                path = self.checkpoint_path(name)
                for candidate in (path, previous_path(path)):
                    if os.path.exists(candidate):
                        os.remove(candidate)
                        removed += 1
        return removed


def find_sweep_directories(root: str, recursive: bool = True) -> list:
    """``root`` (if it is one) and, ``recursive``, every sweep directory below it, sorted."""
    if not recursive:
        return [SweepDirectory(root)] if SweepDirectory(root).is_sweep() else []
    found = []
    for here, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d not in SUBDIRECTORIES)
        if SweepDirectory.MANIFEST in files:
            found.append(SweepDirectory(here))
    return found


def sweep_directory_of(path: str):
    """The innermost sweep directory (a directory holding ``sweep.json``) among the
    directories holding ``path`` (lexically, links not resolved), or None: what a file
    written at ``path`` falls under (a movie beside ``tasks/NAME.h5``)."""
    here = os.path.dirname(os.path.abspath(str(path)))
    while True:
        if os.path.lexists(os.path.join(here, SweepDirectory.MANIFEST)):
            return SweepDirectory(here)
        parent = os.path.dirname(here)
        if parent == here:
            return None
        here = parent


def _shared(path) -> bool:
    """Whether ``path`` is a regular file another name shares (a hard link)."""
    try:
        status = os.lstat(path)
    except FileNotFoundError:
        return False
    return stat.S_ISREG(status.st_mode) and status.st_nlink > 1


def _stamp() -> str:
    """The UTC time stamp of quarantined files (``20260101T120000Z``)."""
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")


def _open_text(path):
    """``path`` opened for reading as UTF-8 text, never through a link (``LinkRefused``) nor
    a FIFO, device or directory (``FileKindError``): ``store.atomic.open_regular``."""
    return io.TextIOWrapper(open_regular(path), encoding="utf-8")


def _read(path, text):
    """The content of ``path`` (str or bytes), None when it does not exist; empty when it
    cannot be read, is a link or is no regular file (``verify`` reports it as damaged)."""
    try:
        handle = open_regular(path)
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return "" if text else b""
    try:
        with handle:
            data = handle.read()
        return data.decode("utf-8") if text else data
    except (OSError, UnicodeDecodeError):
        return "" if text else b""
