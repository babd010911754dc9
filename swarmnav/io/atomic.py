"""Atomic output: a file (or a whole directory) appears complete or not at all.

Every writer of :mod:`swarmnav.io` goes through these helpers, so an exception half-way (a bad
record, a full disk, Ctrl-C) never leaves a file behind that looks valid:

* :func:`atomic_output` writes into a temporary file in the target's directory and renames it
  over the target when the ``with`` block ends without an exception (``os.replace`` is atomic on
  POSIX within one file system); on an exception the temporary file is deleted and the target is
  left as it was.
* :func:`atomic_directory` does the same for a directory (a drive): the files are written into a
  temporary sibling directory that is renamed into place at the end. An existing target is
  refused unless ``overwrite=True``; then it is replaced if it is empty or looks like what is
  being written (it holds ``marker``, e.g. ``drive.json``), by renaming it aside, renaming the
  new directory into place and only then deleting the old one. Anything else (a directory of
  unrelated files, a regular file) is never deleted.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from swarmnav.errors import InputError


class OutputExistsError(InputError):
    """The output path exists and may not be replaced."""


def _tmp_prefix(target: Path) -> str:
    return f".{target.name}.tmp-"


@contextlib.contextmanager
def atomic_path(path, suffix: str = ""):
    """Yield a temporary :class:`~pathlib.Path` beside ``path``; rename it to ``path`` on success.

    For writers that want a file name rather than a file object (``matplotlib.savefig``,
    ``numpy.save``). The temporary name keeps ``suffix`` (default: the target's), so libraries
    that choose a format by extension still do.
    """
    target = Path(path)
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(parent, "the output directory does not exist")
    if target.is_dir():
        raise OutputExistsError(target, "is a directory; expected a file name to write")
    fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(target), suffix=suffix or target.suffix,
                               dir=parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_output(path, mode: str = "w", encoding: str | None = "utf-8", newline: str | None = ""):
    """Open a temporary file beside ``path`` for writing; rename it to ``path`` on success.

    Parameters
    ----------
    path : str or Path
        The file to (re)place.
    mode : str
        ``"w"`` (text, UTF-8, ``\\n`` line ends) or ``"wb"``.

    Yields
    ------
    file object
        Write to it inside the ``with`` block. On an exception the temporary file is removed
        and ``path`` is untouched.
    """
    if "b" in mode:
        encoding = newline = None
    with atomic_path(path) as tmp:
        with open(tmp, mode, encoding=encoding, newline=newline) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _replaceable(target: Path, marker: str | None) -> bool:
    if not target.is_dir() or target.is_symlink():
        return False
    entries = list(target.iterdir())
    return not entries or (marker is not None and (target / marker).is_file())


@contextlib.contextmanager
def atomic_directory(path, overwrite: bool = False, marker: str | None = None):
    """Yield a temporary sibling directory; rename it to ``path`` on success.

    Parameters
    ----------
    path : str or Path
        The directory to create.
    overwrite : bool
        Replace an existing ``path`` that is empty or holds ``marker``. Without it an existing
        non-empty ``path`` raises :class:`OutputExistsError` before anything is written (an empty
        directory is always replaced).
    marker : str, optional
        A file name whose presence shows that an existing directory is one of ours.
    """
    target = Path(path)
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(parent, "the output's parent directory does not exist")
    if target.exists() or target.is_symlink():
        if not target.is_dir() or target.is_symlink():
            raise OutputExistsError(target, "exists and is not a directory; will not replace it")
        empty = not any(target.iterdir())
        if not empty and not overwrite:
            raise OutputExistsError(target, "exists already; choose another output or allow "
                                            "overwriting it")
        if not _replaceable(target, marker):
            raise OutputExistsError(target, f"exists and does not look like an output of this "
                                            f"kind (no {marker}); will not replace it")
    tmp = Path(tempfile.mkdtemp(prefix=_tmp_prefix(target), dir=parent))
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~_umask())
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=parent))
            os.replace(target, old / target.name)
            try:
                os.replace(tmp, target)
            except BaseException:
                os.replace(old / target.name, target)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
