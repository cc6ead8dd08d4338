"""The ensemble solver, its NumPy reference, the time schemes, registered terms, recorders, peers."""
