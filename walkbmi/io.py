"""Atomic file writes: a killed or failing run never leaves a half-written artifact behind.

Every writer goes through :func:`atomic_write`: the content goes to a temporary file in the
target's folder (same file system; a name unique to this process and call, so concurrent runs do not
collide), which :func:`os.replace` then puts in place in one step.
"""
from __future__ import annotations

import json
import os
import uuid
from contextlib import contextmanager
from pathlib import Path

import numpy as np


@contextmanager
def atomic_write(path, mode: str = "wb"):
    """Open a temporary file beside ``path``; on success it replaces ``path`` atomically.

    Parameters
    ----------
    path : str or Path
        The file to write. Its folder must exist.
    mode : str
        ``"wb"`` (default) or ``"w"`` (text, UTF-8).

    Yields
    ------
    file
        The open temporary file. If the ``with`` block raises, it is removed and ``path`` is
        left as it was.

    Raises
    ------
    ValueError
        If ``mode`` is neither ``"wb"`` nor ``"w"``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from walkbmi.io import atomic_write
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> with atomic_write(target, "w") as f:
    ...     _ = f.write("done")
    >>> target.read_text()
    'done'
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
    path = Path(path)
    # exclusive creation of a name unique to this process and call (open, unlike mkstemp,
    # keeps the umask's permissions, so the artifact gets the mode of any other new file)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.part")
    try:
        with open(tmp, mode.replace("w", "x"), **({} if "b" in mode else {"encoding": "utf-8"})) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically.

    Parameters
    ----------
    path : str or Path
        Target file (its folder must exist).
    text : str
        The content.

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from walkbmi.io import write_text
    >>> p = write_text(pathlib.Path(tempfile.mkdtemp()) / "note.txt", "hello")
    >>> p.read_text()
    'hello'
    """
    with atomic_write(path, "w") as f:
        f.write(text)
    return Path(path)


def write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`).

    Parameters
    ----------
    path : str or Path
        Target file (its folder must exist).
    data : bytes
        The content.

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from walkbmi.io import write_bytes
    >>> write_bytes(pathlib.Path(tempfile.mkdtemp()) / "blob.bin", b"ok").read_bytes()
    b'ok'
    """
    with atomic_write(path, "wb") as f:
        f.write(data)
    return Path(path)


def write_json(path, obj, indent: int | None = 2) -> Path:
    """Write ``obj`` as JSON (``json.dumps(obj, indent=indent)``) to ``path`` atomically.

    Parameters
    ----------
    path : str or Path
        Target file (its folder must exist).
    obj
        A JSON-serializable object (see :func:`walkbmi.jsonable.jsonable` for numpy values).
    indent : int or None
        Passed to :func:`json.dumps`.

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import json, tempfile, pathlib
    >>> from walkbmi.io import write_json
    >>> p = write_json(pathlib.Path(tempfile.mkdtemp()) / "s.json", {"rho": 0.5})
    >>> json.loads(p.read_text())
    {'rho': 0.5}
    """
    return write_text(path, json.dumps(obj, indent=indent))


def write_npy(path, array) -> Path:
    """Write one numpy array as ``.npy`` (:func:`numpy.save`) to ``path`` atomically.

    Parameters
    ----------
    path : str or Path
        Target file (its folder must exist); no suffix is appended.
    array : array_like
        The array.

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from walkbmi.io import write_npy
    >>> p = write_npy(pathlib.Path(tempfile.mkdtemp()) / "A.npy", np.eye(2))
    >>> np.load(p).tolist()
    [[1.0, 0.0], [0.0, 1.0]]
    """
    with atomic_write(path, "wb") as f:
        np.save(f, array)
    return Path(path)


def write_npz(path, compressed: bool = False, **arrays) -> Path:
    """Write numpy arrays as one ``.npz`` to ``path`` atomically (no suffix is appended).

    Parameters
    ----------
    path : str or Path
        Target file (its folder must exist).
    compressed : bool
        :func:`numpy.savez_compressed` instead of :func:`numpy.savez`.
    **arrays
        The arrays, by name.

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from walkbmi.io import write_npz
    >>> p = write_npz(pathlib.Path(tempfile.mkdtemp()) / "x.npz", x=np.arange(3))
    >>> np.load(p)["x"].tolist()
    [0, 1, 2]
    """
    with atomic_write(path, "wb") as f:
        (np.savez_compressed if compressed else np.savez)(f, **arrays)
    return Path(path)
