"""What every benchmark records about the machine it ran on."""
from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import casadi
import numpy

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict:
    """Platform, processor, core count and library versions."""
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "numpy": numpy.__version__, "casadi": casadi.__version__}


def read_rows(path) -> list[dict]:
    """The finished runs in the JSON-lines file ``path`` (none when it does not exist yet)."""
    try:
        with open(path) as fh:
            return [json.loads(line) for line in fh if line.strip()]
    except FileNotFoundError:
        return []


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
