//! sali tests
