//! Differential: where both the fast connectivity reader and the serde_json fallback accept a file, they agree.
#![no_main]
use libfuzzer_sys::fuzz_target;
use sali_eval::connectivity::{fast_reader_fields, serde_reader_fields};

fuzz_target!(|data: &[u8]| {
    let (Some(fast), Some(slow)) = (fast_reader_fields(data), serde_reader_fields(data)) else { return };
    assert_eq!(fast.len(), slow.len());
    for (f, s) in fast.iter().zip(&slow) {
        assert_eq!(f.0, s.0);
        assert_eq!(f.1.map(f64::to_bits), s.1.map(f64::to_bits), "pose of {}", f.0);
        assert_eq!(f.2, s.2);
        assert_eq!(f.3, s.3);
    }
});
