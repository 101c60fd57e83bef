"""Where numba keeps the compiled code: a directory named after the compiled sources themselves.

numba's own cache (``cache=True``) is checked against the file of each compiled function only. The dynamics call
each model's functions in another file, and numba inlines them: after an edit of a model, or a ``git pull`` that
changed one, the cached dynamics would still run the old model. A directory keyed by a hash of every source that
holds compiled code cannot hold code of other sources; a new version compiles afresh, once.
A user's own ``NUMBA_CACHE_DIR`` is left alone.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def compiled_sources(root: Path = PACKAGE) -> list[Path]:
    """The package's Python files that import numba, in a stable order."""
    return sorted(p for p in root.rglob("*.py") if b"import numba" in p.read_bytes())


def source_key(root: Path = PACKAGE) -> str:
    digest = hashlib.sha256()
    for path in compiled_sources(root):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_dirs(root: Path = PACKAGE) -> list[Path]:
    """Where to keep it, in order of preference: the user's cache directory, else a private temporary one."""
    name = f"numba-{source_key(root)}"
    out = []
    try:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        out.append(base / "auvfleet" / name)
    except RuntimeError:  # no home directory (a container run under an unknown user id)
        pass
    out.append(Path(tempfile.gettempdir()) / f"auvfleet-{os.getuid() if hasattr(os, 'getuid') else 'user'}" / name)
    return out


def configure() -> None:
    """Point numba at the cache of these sources, unless the user chose one; call before numba is imported.
    If no directory can be made at all, numba falls back to its own cache beside the sources."""
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    try:
        candidates = cache_dirs()
    except OSError:  # the sources cannot be read: numba will fail more clearly when it tries
        return
    for path in candidates:
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(path, os.W_OK):
            os.environ["NUMBA_CACHE_DIR"] = str(path)
            return
