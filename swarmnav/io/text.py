"""Reading a whole input file as text, with one clear error for each way it can fail."""
from __future__ import annotations

from pathlib import Path

from swarmnav.errors import InputError


def read_text(path, expected: str) -> str:
    """The UTF-8 text of ``path`` (a byte-order mark is dropped).

    Parameters
    ----------
    path : str or Path
    expected : str
        What the file should be, for the messages (``"a CSV file"``, ``"a JSON file"``).

    Raises
    ------
    InputError
        Missing, a directory, unreadable, or not UTF-8.
    """
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except IsADirectoryError:
        raise InputError(path, f"is a directory; expected {expected}") from None
    except UnicodeDecodeError as err:
        raise InputError(path, f"not UTF-8 text (byte {err.start})") from None
    except OSError as err:
        raise InputError(path, f"cannot read {expected}: {err.strerror or err}") from None
