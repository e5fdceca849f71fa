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
"""
import json
import os

from .atomic import is_temporary, write_text
from .checkpoint import previous_path
from .lock import LOCK_NAME, DirectoryLock

#: Sub-directories of a sweep directory that hold no nested sweep.
SUBDIRECTORIES = ("tasks", "checkpoints", "logs", "figures")


class SweepDirectory:
    """Paths, manifest and housekeeping of one sweep directory at ``path``."""

    MANIFEST = "sweep.json"
    SPEC = "sweep.toml"

    def __init__(self, path: str):
        self.path = str(path)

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
        return self.file("tasks", f"{name}.h5")

    def summary_path(self, name: str) -> str:
        return self.file("tasks", f"{name}.json")

    def checkpoint_path(self, name: str) -> str:
        return self.file("checkpoints", f"{name}.ckpt.h5")

    def lock(self) -> DirectoryLock:
        """The directory's exclusive lock (``store.lock``); the directory must exist."""
        return DirectoryLock(self.path)

    def log_path(self, rank: int) -> str:
        return self.file("logs", f"rank{rank}.log")

    # ------------------------------------------------------------------ state
    def is_sweep(self) -> bool:
        """True once the manifest exists."""
        return os.path.exists(self.manifest_path)

    def is_finished(self, name: str) -> bool:
        return os.path.exists(self.result_path(name))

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
        with open(self.manifest_path) as handle:
            return json.load(handle)

    def read_spec(self) -> str:
        with open(self.spec_path) as handle:
            return handle.read()

    def read_summary(self, name: str) -> dict:
        with open(self.summary_path(name)) as handle:
            return json.load(handle)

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
            return (f"{self.manifest_path} is unreadable ({error}); move it away or choose "
                    f"another --out")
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
