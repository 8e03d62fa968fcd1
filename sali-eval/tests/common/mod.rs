//! Finding `../shared` (the real data and the peers' reference outputs) from tests: see `sali-testkit`.

pub use sali_testkit::shared;
