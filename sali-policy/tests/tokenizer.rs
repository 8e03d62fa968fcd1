//! tokenizer tests
