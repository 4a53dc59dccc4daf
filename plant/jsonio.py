"""Strict JSON: a value that does not exist or is not finite is written as ``null``.

:func:`strict` replaces every non-finite float (NaN, inf) by None, so ``json.dumps(...,
allow_nan=False)`` never writes the non-standard ``NaN``/``Infinity`` tokens;
:func:`write_json_atomic` writes such JSON so that a reader sees the old file or the whole new
one, never a part (:func:`write_text_atomic` for any text).
"""

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np


def strict(value):
    """``value`` with every non-finite float (NaN, inf) replaced by None, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    if isinstance(value, np.generic):
        return strict(value.item())
    return value


def dumps(data, indent=2) -> str:
    """``data`` as strict JSON text (:func:`strict`, then ``allow_nan=False``)."""
    return json.dumps(strict(data), indent=indent, allow_nan=False)


def write_json_atomic(path: Path | str, data, indent=2) -> Path:
    """Write ``data`` as strict JSON to ``path`` atomically (:func:`write_text_atomic`)."""
    return write_text_atomic(path, dumps(data, indent))


def write_text_atomic(path: Path | str, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temp file in the same folder, fsync, rename): a
    reader sees the old file or the whole new one, never a part. An ``OSError`` (unwritable
    folder, full disk) names ``path`` and leaves no temporary file behind."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as error:  # name the file asked for, not the temporary one
        raise type(error)(error.errno, error.strerror, str(error.filename or path)) from None
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600: give the file the usual permissions
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError as error:  # a full disk: nothing half-written is left, the error names ``path``
        Path(tmp).unlink(missing_ok=True)
        raise type(error)(error.errno, error.strerror, str(path)) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
