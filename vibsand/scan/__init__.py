"""Scenes to members to runs to verdicts: schema, space, runner, ramps, refinement, Dask, reproduction."""
