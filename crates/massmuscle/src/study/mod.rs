//! Grids and sweeps (filled in by the study work).
