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
