//! R2R/REVERIE evaluation.
