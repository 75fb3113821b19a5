"""The former name of :mod:`fuzzyrl.fuzzy.fll`, kept so ``fuzzyrl.io.load_fll`` still works."""

from .fuzzy.fll import FllError, dump_fll, load_fll

__all__ = ["FllError", "dump_fll", "load_fll"]
