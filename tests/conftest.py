"""Shared test settings: the repository root is importable, figures render off-screen."""
import os

os.environ.setdefault("MPLBACKEND", "Agg")
