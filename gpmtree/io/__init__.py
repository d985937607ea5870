"""HDF5 snapshots and checkpoints."""
