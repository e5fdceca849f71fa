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
    (``verify``); without one, only a run file of a format before seals (``format_version``
    below ``runfile.SEALED_SINCE_FORMAT``, or none) is read, with ``sealed`` False: a later
    one's damage could not be seen. ``RunFileError`` in one line otherwise (a missing file, a
    directory, a FIFO or device (never opened), a damaged or unsealed file). The bytes are
    those checked: read them (``io.BytesIO``), not the path again.
    """
    import os
    import stat

    from .atomic import file_kind

    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise RunFileError(f"{path}: no such run file") from None
    except OSError as error:
        raise RunFileError(f"{path}: cannot be read ({error.strerror or error})") from None
    if stat.S_ISDIR(mode):
        raise RunFileError(f"{path}: is a directory, not a run file")
    if not stat.S_ISREG(mode):
        raise RunFileError(f"{path}: is not a regular file ({file_kind(mode)})")
    summary = summary_path_of(path)
    try:
        with open(path, "rb") as handle:
            data = handle.read()
        text = None
        if os.path.lexists(summary):
            if not os.path.isfile(summary):
                raise RunFileError(f"{path}: its summary {summary} is not a regular file")
            with open(summary, encoding="utf-8", errors="replace") as handle:
                text = handle.read()
    except OSError as error:
        raise RunFileError(f"{path}: cannot be read ({error.strerror or error})") from None
    if text is not None:
        problem = verify(text, data)
        if problem is None:
            return data, True
        if not (problem.startswith("summary unsealed") and _before_seals(data) is True):
            raise RunFileError(f"{path}: {problem} (its seal is in {summary})")
        return data, False  # a task finished before seals, with its unsealed summary
    legacy = _before_seals(data)
    if legacy is None:
        raise RunFileError(f"{path}: not an HDF5 file (damaged or truncated), and no sealed "
                           f"summary {summary} beside it")
    if not legacy:
        raise RunFileError(f"{path}: no sealed summary {summary} beside it, so its content "
                           f"cannot be checked (simulate --out and sweeps write one)")
    return data, False


def _before_seals(data: bytes):
    """True for the bytes of an HDF5 file of a run-file format before seals (its
    ``format_version`` below ``runfile.SEALED_SINCE_FORMAT``, or none), False for a later one,
    None for bytes HDF5 cannot open."""
    import io

    import h5py

    from .runfile import SEALED_SINCE_FORMAT

    try:
        with h5py.File(io.BytesIO(data), "r") as h5:
            version = h5.attrs.get("format_version")
    except Exception:  # noqa: BLE001 (any damage: the caller says what is known)
        return None
    try:
        return version is None or int(version) < SEALED_SINCE_FORMAT
    except (TypeError, ValueError):
        return False
