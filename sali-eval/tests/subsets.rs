//! The instruction subsets on real R2R val_unseen instructions.

mod common;

use std::collections::HashMap;

use sali_eval::R2rEpisode;
use sali_eval::subsets::{Subset, classify, count_terms};

#[test]
fn subsets_of_r2r_val_unseen() {
    let Some(path) = common::shared("data/r2r/R2R_val_unseen.json") else { return };
    let episodes: Vec<R2rEpisode> = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    let instructions: Vec<&str> = episodes.iter().flat_map(|e| e.instructions.iter().map(String::as_str)).collect();
    let mut sizes: HashMap<Subset, usize> = HashMap::new();
    let mut without_terms = 0;
    for text in &instructions {
        for s in classify(text) {
            *sizes.entry(s).or_default() += 1;
        }
        let c = count_terms(text);
        if c.rooms + c.objects == 0 {
            without_terms += 1;
        }
    }
    let n = instructions.len();
    eprintln!("val_unseen: {n} instructions, subsets {sizes:?}, {without_terms} without any term");
    // The lexicons cover R2R's vocabulary: almost every instruction names a room or an object.
    assert!(without_terms * 50 < n, "{without_terms} of {n} instructions have no room or object term");
    // Each subset is a real slice of the split, and the rich one is the largest (R2R instructions are landmark-heavy).
    for s in Subset::ALL {
        assert!(sizes.get(&s).copied().unwrap_or(0) * 100 > n, "{s} has {:?} of {n}", sizes.get(&s));
    }
    assert!(sizes[&Subset::S3] > sizes[&Subset::S1] && sizes[&Subset::S3] > sizes[&Subset::S2]);
}
