//! Finding `/work/shared` reference data from tests (`SALI_SHARED`, `SALI_REQUIRE_SHARED`).
#![allow(dead_code)]

#[allow(unused_imports)]
pub use sali_testkit::{shared, shared_dir};
