//! A WordPiece `vocab.txt`, then an instruction through it.
#![no_main]
use libfuzzer_sys::fuzz_target;
use sali_policy::BertTokenizer;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(tok) = BertTokenizer::from_vocab_text(text, 16) {
            let _ = tok.encode("Walk past the kitchen counter and stop at the bathroom door.");
        }
    }
});
