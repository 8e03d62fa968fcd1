//! convert tests
