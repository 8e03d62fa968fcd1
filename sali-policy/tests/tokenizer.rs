//! WordPiece tokenizer on a small hand-made vocab (`tests/data/vocab.txt`, ids = line numbers).

use sali_policy::{BertTokenizer, DUET_MAX_INSTR_LEN};

fn vocab() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/vocab.txt")
}

#[test]
fn lower_cases_splits_punctuation_and_word_pieces() {
    let tok = BertTokenizer::from_vocab_file(&vocab(), DUET_MAX_INSTR_LEN).expect("vocab");
    let text = "Walk past the Bedrooms, turn LEFT into the kitchen.";
    assert_eq!(
        tok.tokens(text).expect("tokens"),
        [
            "[CLS]", "walk", "past", "the", "bed", "##room", "##s", ",", "turn", "left", "into", "the", "kitchen", ".",
            "[SEP]"
        ]
    );
    assert_eq!(tok.encode(text).expect("ids"), [2, 9, 18, 8, 19, 20, 21, 6, 10, 11, 13, 8, 14, 5, 3]);
}

#[test]
fn unknown_words_and_accents() {
    let tok = BertTokenizer::from_vocab_file(&vocab(), DUET_MAX_INSTR_LEN).expect("vocab");
    // "Stáirs" loses its accent (strip_accents with lowercase, as bert-base-uncased); "zebra" is unknown.
    assert_eq!(tok.tokens("Stáirs zebra!").expect("tokens"), ["[CLS]", "stair", "##s", "[UNK]", "!", "[SEP]"]);
}

#[test]
fn truncation_is_duets_prefix_cut() {
    let tok = BertTokenizer::from_vocab_file(&vocab(), 4).expect("vocab");
    // DUET keeps instr_encoding[:max_len]: the [SEP] is cut with the tail.
    assert_eq!(tok.encode("walk left and stop").expect("ids"), [2, 9, 11, 26]);
    assert_eq!(tok.encode("stop").expect("ids"), [2, 15, 3]);
}

#[test]
fn batch_is_padded_with_masks() {
    let tok = BertTokenizer::from_vocab_file(&vocab(), DUET_MAX_INSTR_LEN).expect("vocab");
    let (ids, masks) = tok.encode_batch(&["stop", "walk left"]).expect("batch");
    assert_eq!(ids.to_vec2::<i64>().expect("ids"), [[2, 15, 3, 0], [2, 9, 11, 3]]);
    assert_eq!(masks.to_vec2::<u8>().expect("masks"), [[1, 1, 1, 0], [1, 1, 1, 1]]);
}

#[test]
fn bad_vocab_is_a_typed_error() {
    let err = BertTokenizer::from_vocab_text("[PAD]\n[UNK]\nwalk\n", 200).expect_err("no [CLS]");
    assert!(err.to_string().contains("[CLS]"), "{err}");
    let err = BertTokenizer::from_vocab_text("[PAD]\n[UNK]\n[CLS]\n[SEP]\nwalk\nwalk\n", 200).expect_err("dup");
    assert!(err.to_string().contains("duplicate"), "{err}");
    let err = BertTokenizer::from_vocab_file(std::path::Path::new("/nonexistent/vocab.txt"), 200).expect_err("absent");
    assert!(err.to_string().contains("/nonexistent/vocab.txt"), "{err}");
}
