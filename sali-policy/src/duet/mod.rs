//! DUET's tooling: reading its `.pt` checkpoints into safetensors under the model's key names ([`checkpoint`]),
//! its recorded reference folders ([`mod@reference`]) and the parity checks against them ([`parity`]), and synthetic
//! inputs of DUET's shapes for benchmarks ([`synthetic`]).

pub mod checkpoint;
pub mod parity;
pub mod reference;
pub mod synthetic;
