"""Checksums of finished results, and JSON that is strict.

A finished task is two files (``store.sweepdir``): its run file ``NAME.h5`` and its summary
``NAME.json``. The summary carries a seal::

    "integrity": {"algorithm": "sha256",
                  "result_sha256": <SHA-256 of the run file's bytes>,
                  "result_bytes": <its size>,
                  "summary_sha256": <SHA-256 of the summary's canonical JSON without the seal>}

``seal(summary, result_bytes)`` adds it; ``verify(summary_text, result_bytes)`` checks both
files against it and returns None or the reason, in a few words. A bit flip anywhere in either
file, a truncation, an edited value (``"outcome"`` say) or a missing file is caught; a file
written before seals existed is reported as unsealed.

JSON: Python's ``json`` writes ``NaN`` and ``Infinity``, which are not JSON (pandas, jq and
JavaScript refuse them). ``strict(value)`` replaces every non-finite float by ``null`` and
lists where under ``"non_finite"`` (``{"errors.A_error": "nan"}``), so nothing is lost.
"""
import hashlib
import json
import math

ALGORITHM = "sha256"
SEAL = "integrity"
NON_FINITE = "non_finite"


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def canonical(value) -> bytes:
    """The JSON bytes a digest is taken of: sorted keys, no spaces, strict."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def seal(summary: dict, result_bytes: bytes) -> dict:
    """``summary`` (strict JSON values) with its seal added."""
    body = {key: value for key, value in summary.items() if key != SEAL}
    body[SEAL] = {"algorithm": ALGORITHM, "result_sha256": sha256(result_bytes),
                  "result_bytes": len(result_bytes), "summary_sha256": sha256(canonical(body))}
    return body


def summary_digest(summary: dict) -> str:
    return sha256(canonical({key: value for key, value in summary.items() if key != SEAL}))


def verify(summary_text: str | None, result_bytes: bytes | None) -> str | None:
    """None when both files are present and match their seal; else why not."""
    if summary_text is None and result_bytes is None:
        return "missing"
    if summary_text is None:
        return "summary missing (the run file alone is not trusted)"
    try:
        summary = json.loads(summary_text)
    except (ValueError, RecursionError):  # (deep nesting: json recurses once per level)
        return "summary unreadable (not JSON: truncated or damaged)"
    if not isinstance(summary, dict):
        return "summary damaged (not a JSON object)"
    stamp = summary.get(SEAL)
    if not isinstance(stamp, dict):
        return "summary unsealed (written by code before checksums, or the seal was removed)"
    try:
        if summary_digest(summary) != stamp.get("summary_sha256"):
            return "summary checksum mismatch (edited or damaged)"
    except (ValueError, RecursionError):
        return "summary damaged (non-finite numbers)"
    if result_bytes is None:
        return "run file missing"
    if len(result_bytes) != stamp.get("result_bytes"):
        return (f"run file truncated or damaged ({len(result_bytes)} bytes, sealed with "
                f"{stamp.get('result_bytes')})")
    if sha256(result_bytes) != stamp.get("result_sha256"):
        return "run file checksum mismatch (damaged)"
    return None


def strict(value, where="", found=None):
    """``(value with non-finite floats as None, {path: "nan"|"inf"|"-inf"})``."""
    found = {} if found is None else found
    if isinstance(value, float) and not math.isfinite(value):
        found[where] = "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        return None, found
    if isinstance(value, dict):
        return {k: strict(v, f"{where}.{k}" if where else str(k), found)[0]
                for k, v in value.items()}, found
    if isinstance(value, (list, tuple)):
        return [strict(v, f"{where}[{i}]", found)[0] for i, v in enumerate(value)], found
    return value, found


def strict_document(value: dict) -> dict:
    """A JSON object made strict, with its ``"non_finite"`` map when anything was replaced."""
    clean, found = strict(value)
    if found:
        clean[NON_FINITE] = found
    return clean


# ---------------------------------------------------------------------------------------------
# every reader of a run file: its seal first

class RunFileError(ValueError):
    """A run file that cannot be read or whose seal does not verify; one line naming it."""


def summary_path_of(run_path: str) -> str:
    """The sealed summary beside a run file: ``NAME.h5`` -> ``NAME.json`` (a sweep's tasks,
    ``simulate --out``, ``SimulationResult.write``); another name gets ``.json`` appended."""
    run_path = str(run_path)
    stem = run_path[:-3] if run_path.endswith(".h5") else run_path
    return stem + ".json"


def sealed_summary_text(summary: dict, result_bytes: bytes) -> str:
    """The summary file of a run file's bytes: strict JSON, sealed, one key a line."""
    def plain(value):
        if hasattr(value, "tolist"):
            return value.tolist()
        raise TypeError(f"not JSON serialisable: {type(value).__name__}")

    body = strict_document(json.loads(json.dumps(summary, default=plain)))
    return json.dumps(seal(body, result_bytes), indent=1, allow_nan=False) + "\n"


def write_sealed_run(path: str, result_bytes: bytes, summary: dict) -> None:
    """The run file ``path`` and its sealed summary beside it (``summary_path_of``), each
    atomically: the summary first, the run file last (as a sweep's task is finished)."""
    from .atomic import write_bytes, write_text

    write_text(summary_path_of(path), sealed_summary_text(summary, result_bytes))
    write_bytes(path, result_bytes)


def read_sealed(path: str) -> tuple:
    """``(bytes, sealed)`` of the run file ``path``, its seal checked first.

    With a summary beside it (``summary_path_of``) the file's bytes must match its seal
    (``verify``); without one, only a run file of a format before seals (``is_before_seals``)
    is read, with ``sealed`` False: a later one's damage could not be seen. ``RunFileError`` in
    one line otherwise (a missing file, a symbolic link (never followed, neither the run file's
    nor its summary's: ``store.atomic.open_regular``), a directory, a FIFO or device (never
    read), a damaged or unsealed file). The bytes are those checked: read them
    (``io.BytesIO``), not the path again.
    """
    import os
    import stat

    from .atomic import FileKindError, LinkRefused, file_kind, open_regular

    summary = summary_path_of(path)
    try:
        with open_regular(path) as handle:
            data = handle.read()
        text = None
        if os.path.lexists(summary):
            with open_regular(summary) as handle:
                text = handle.read().decode("utf-8", errors="replace")
    except FileNotFoundError as error:
        if error.filename is not None and os.path.abspath(error.filename) == \
                os.path.abspath(summary):
            raise RunFileError(f"{path}: its summary {summary} vanished while read") from None
        raise RunFileError(f"{path}: no such run file") from None
    except LinkRefused:
        raise RunFileError(f"{path}: a symbolic link (it or its summary {summary}): run files "
                           f"are never read through a link; name the file itself") from None
    except FileKindError as error:
        if error.path == summary:
            raise RunFileError(f"{path}: its summary {summary} is not a regular file") \
                from None
        if stat.S_ISDIR(error.mode):
            raise RunFileError(f"{path}: is a directory, not a run file") from None
        raise RunFileError(f"{path}: is not a regular file ({file_kind(error.mode)})") \
            from None
    except OSError as error:
        raise RunFileError(f"{path}: cannot be read ({error.strerror or error})") from None
    if text is not None:
        problem = verify(text, data)
        if problem is None:
            return data, True
        if not (problem.startswith("summary unsealed") and is_before_seals(data)):
            raise RunFileError(f"{path}: {problem} (its seal is in {summary})")
        return data, False  # a task finished before seals, with its unsealed summary
    version = run_file_format(data)
    if version is None:
        raise RunFileError(f"{path}: not an HDF5 file (damaged or truncated), and no sealed "
                           f"summary {summary} beside it")
    if version == 0:
        raise RunFileError(f"{path}: not a readable run file (an HDF5 file, but not a run "
                           f"file: no format_version; and no sealed summary {summary} "
                           f"beside it)")
    if not is_before_seals(data):
        raise RunFileError(f"{path}: no sealed summary {summary} beside it, so its content "
                           f"cannot be checked (simulate --out and sweeps write one)")
    return data, False


def run_file_format(data: bytes):
    """The ``format_version`` (an int >= 1) of a run file's bytes; 0 for an HDF5 file without
    a readable one (not a run file: every run file ever written has it), None for bytes HDF5
    cannot open."""
    import io

    import h5py

    try:
        with h5py.File(io.BytesIO(data), "r") as h5:
            version = h5.attrs.get("format_version")
    except Exception:  # noqa: BLE001 (any damage: the caller says what is known)
        return None
    try:
        version = int(version)
    except (TypeError, ValueError):
        return 0
    return version if version >= 1 else 0


def is_before_seals(data: bytes) -> bool:
    """The one rule for a legacy run file (``read_sealed``, ``SweepDirectory.is_finished``):
    the bytes of a run file of a format before seals (``format_version`` an integer from 1
    to below ``runfile.SEALED_SINCE_FORMAT``). An unsealed summary beside it is legacy, not
    damage; beside any other file (a later format, no format_version, not HDF5) it is damage."""
    from .runfile import SEALED_SINCE_FORMAT

    version = run_file_format(data)
    return version is not None and 1 <= version < SEALED_SINCE_FORMAT
