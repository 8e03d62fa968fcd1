//! BERT WordPiece tokenizer from a `vocab.txt`, built in code (offline, no `tokenizer.json` needed).
//!
//! Pipeline as bert-base-uncased: BERT normaliser (clean text, CJK spacing, strip accents, lower-case),
//! BERT pre-tokeniser (whitespace + punctuation), WordPiece (`##` continuation, `[UNK]`), then
//! `[CLS] … [SEP]`. Truncation is DUET's: the full encoding is cut to the first `max_instr_len` ids
//! (`instr_encoding[:200]`), so a long instruction loses its `[SEP]`, as in DUET.

use std::collections::HashMap;
use std::path::Path;

use tokenizers::Tokenizer;
use tokenizers::models::wordpiece::WordPiece;
use tokenizers::normalizers::bert::BertNormalizer;
use tokenizers::pre_tokenizers::bert::BertPreTokenizer;
use tokenizers::processors::bert::BertProcessing;

use crate::error::{PolicyError, Result};

/// DUET's `max_instr_len`.
pub const DUET_MAX_INSTR_LEN: usize = 200;

/// A lower-casing BERT WordPiece tokenizer.
#[derive(Debug, Clone)]
pub struct BertTokenizer {
    inner: Tokenizer,
    max_len: usize,
    pad_id: u32,
}

impl BertTokenizer {
    /// Read a `vocab.txt` (one token per line, id = line number).
    pub fn from_vocab_file(path: &Path, max_len: usize) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|source| PolicyError::Io { path: path.to_path_buf(), source })?;
        Self::from_vocab_text(&text, max_len)
    }

    /// Build from the contents of a `vocab.txt`.
    pub fn from_vocab_text(text: &str, max_len: usize) -> Result<Self> {
        let mut vocab: HashMap<String, u32> = HashMap::new();
        for (i, line) in text.lines().enumerate() {
            let token = line.trim_end();
            if token.is_empty() {
                continue;
            }
            if vocab.insert(token.to_string(), i as u32).is_some() {
                return Err(PolicyError::Tokenizer(format!("vocab line {}: duplicate token {token:?}", i + 1)));
            }
        }
        let id =
            |t: &str| vocab.get(t).copied().ok_or_else(|| PolicyError::Tokenizer(format!("vocab has no {t} token")));
        let (cls, sep, pad) = (id("[CLS]")?, id("[SEP]")?, id("[PAD]")?);
        id("[UNK]")?;
        if max_len < 2 {
            return Err(PolicyError::Tokenizer(format!("max_len {max_len} < 2")));
        }
        let model = WordPiece::builder()
            .vocab(WordPiece::read_bytes(text.as_bytes()).map_err(|e| PolicyError::Tokenizer(e.to_string()))?)
            .unk_token("[UNK]".into())
            .continuing_subword_prefix("##".into())
            .max_input_chars_per_word(100)
            .build()
            .map_err(|e| PolicyError::Tokenizer(e.to_string()))?;
        let mut inner = Tokenizer::new(model);
        let tok_err = |e: tokenizers::Error| PolicyError::Tokenizer(e.to_string());
        inner
            .with_normalizer(Some(BertNormalizer::new(true, true, None, true)))
            .map_err(tok_err)?
            .with_pre_tokenizer(Some(BertPreTokenizer))
            .with_post_processor(Some(BertProcessing::new(("[SEP]".into(), sep), ("[CLS]".into(), cls))));
        Ok(Self { inner, max_len, pad_id: pad })
    }

    /// Token ids of one instruction: `[CLS] … [SEP]`, cut to `max_len` as DUET does.
    pub fn encode(&self, text: &str) -> Result<Vec<u32>> {
        let enc = self.inner.encode(text, true).map_err(|e| PolicyError::Tokenizer(format!("{text:?}: {e}")))?;
        let mut ids = enc.get_ids().to_vec();
        ids.truncate(self.max_len);
        Ok(ids)
    }

    /// Word pieces of one instruction (for inspection), same truncation.
    pub fn tokens(&self, text: &str) -> Result<Vec<String>> {
        let enc = self.inner.encode(text, true).map_err(|e| PolicyError::Tokenizer(format!("{text:?}: {e}")))?;
        let mut tokens = enc.get_tokens().to_vec();
        tokens.truncate(self.max_len);
        Ok(tokens)
    }

    /// A padded batch: `txt_ids [B, Lt]` (i64, pad id) and `txt_masks [B, Lt]` (u8), Lt = longest.
    pub fn encode_batch(&self, texts: &[&str]) -> Result<(candle_core::Tensor, candle_core::Tensor)> {
        let encoded = texts.iter().map(|t| self.encode(t)).collect::<Result<Vec<_>>>()?;
        let lt = encoded.iter().map(Vec::len).max().unwrap_or(0);
        let mut ids = Vec::with_capacity(texts.len() * lt);
        let mut masks = Vec::with_capacity(texts.len() * lt);
        for e in &encoded {
            for j in 0..lt {
                ids.push(i64::from(e.get(j).copied().unwrap_or(self.pad_id)));
                masks.push(u8::from(j < e.len()));
            }
        }
        let dev = candle_core::Device::Cpu;
        Ok((
            candle_core::Tensor::from_vec(ids, (texts.len(), lt), &dev)?,
            candle_core::Tensor::from_vec(masks, (texts.len(), lt), &dev)?,
        ))
    }
}
