"""Exact periodic states: shooting on the stroboscopic map and continuation in a parameter."""
