"""Experiment grids: a TOML spec of arms x seeds, run resumably as ordinary run folders on local
processes or Ray (``curiofly grid``; docs/grid.md)."""

from curiofly.grid.spec import ArmSpec, Cell, GridSpec, SpecError, load_spec

__all__ = ["ArmSpec", "Cell", "GridSpec", "SpecError", "load_spec"]
