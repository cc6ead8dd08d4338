"""The HDF5 layout and its readers, the run journal, output paths, verification, stored states."""
