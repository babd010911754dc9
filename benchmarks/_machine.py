"""What every benchmark records about the machine it ran on."""
from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import casadi
import numpy

from swarmnav.errors import InputError
from swarmnav.io import runlog

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict:
    """Platform, processor, core count and library versions."""
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "numpy": numpy.__version__, "casadi": casadi.__version__}


def read_rows(path) -> list[dict]:
    """The finished runs in the JSON-lines file ``path`` (none when it does not exist yet),
    read as a run log (:func:`swarmnav.io.runlog.read`: a torn last line is dropped with a
    warning; a broken line ends the study with its file, line and column)."""
    if not Path(path).exists():
        return []
    try:
        return runlog.read(path).rows
    except InputError as err:
        raise SystemExit(str(err)) from None


def append_row(path, row: dict) -> None:
    """Append one finished run to the JSON-lines file ``path`` (a whole line at a time)."""
    with open(path, "a") as fh:
        fh.write(json.dumps(row, default=float) + "\n")


def save(name: str, figures: dict) -> Path:
    """Write ``figures`` with the machine description to ``benchmarks/results/NAME.json``."""
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps({"machine": machine(), **figures}, indent=2, default=float))
    print(f"wrote {path}")
    return path
