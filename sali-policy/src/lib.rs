//! DUET-compatible navigation policy in candle over safetensors weights, with SALI imagination fusion.
