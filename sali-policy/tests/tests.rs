//! Integration tests of sali-policy (one binary; each module is one area).

mod common;
mod convert;
mod features;
mod loading;
mod parity;
mod sali;
mod tokenizer;
mod train;
