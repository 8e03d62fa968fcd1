//! Model configuration, read from DUET's flat BERT-style `config.json`.

use serde::{Deserialize, Serialize};

use crate::error::{PolicyError, Result};

/// Configuration of `GlocalTextPathNavCMT`, with DUET/BERT field names.
///
/// `Default` is DUET's R2R fine-tuning size (bert-base, 9/2/4 layers). Unknown JSON fields
/// (dropout rates, init range, ...) are ignored because they do not matter at inference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Config {
    /// Width of every token (768).
    pub hidden_size: usize,
    /// Attention heads (12).
    pub num_attention_heads: usize,
    /// FFN width (3072).
    pub intermediate_size: usize,
    /// Must be "gelu" (exact erf GELU).
    pub hidden_act: String,
    /// BERT LayerNorm epsilon (1e-12).
    pub layer_norm_eps: f64,
    /// Word-piece vocabulary size.
    pub vocab_size: usize,
    /// Rows of the position table.
    pub max_position_embeddings: usize,
    /// Rows of the token-type table (2: text, panorama).
    pub type_vocab_size: usize,
    /// Language BERT layers (post-LN).
    pub num_l_layers: usize,
    /// Panorama encoder layers (pre-LN).
    pub num_pano_layers: usize,
    /// Cross-modal layers of each of the global and local encoders.
    pub num_x_layers: usize,
    /// View feature width.
    pub image_feat_size: usize,
    /// Angle feature width (4).
    pub angle_feat_size: usize,
    /// Object feature width; 0 = no objects (R2R), > 0 = REVERIE with `og_head`.
    pub obj_feat_size: usize,
    /// Rows of `gmap_step_embeddings`.
    pub max_action_steps: usize,
    /// Graph-aware self-attention in the global branch.
    pub graph_sprels: bool,
    /// Learned global/local fusion (`sap_fuse_linear`); false = fixed 0.5.
    pub glocal_fuse: bool,
    /// Pre-training layout: every x-layer also holds the `lang_*` modules of `forward_lang2visn` (MLM).
    pub use_lang2visn_attn: bool,
    /// Classes of the MRC targets (`image_classifier` output width; DUET: 1000 ImageNet classes).
    pub image_prob_size: usize,
    /// Classes of the object MRC targets; 0 or `image_prob_size` shares `image_classifier`.
    pub obj_prob_size: usize,
    /// Pano encoder norm1/norm2 epsilon (torch `nn.LayerNorm` default 1e-5); not in DUET's JSON.
    pub pano_layer_norm_eps: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            hidden_size: 768,
            num_attention_heads: 12,
            intermediate_size: 3072,
            hidden_act: "gelu".into(),
            layer_norm_eps: 1e-12,
            vocab_size: 30522,
            max_position_embeddings: 512,
            type_vocab_size: 2,
            num_l_layers: 9,
            num_pano_layers: 2,
            num_x_layers: 4,
            image_feat_size: 768,
            angle_feat_size: 4,
            obj_feat_size: 0,
            max_action_steps: 100,
            graph_sprels: true,
            glocal_fuse: true,
            use_lang2visn_attn: false,
            image_prob_size: 1000,
            obj_prob_size: 0,
            pano_layer_norm_eps: 1e-5,
        }
    }
}

impl Config {
    /// A tiny config for tests (hidden 32, 2 heads, 1 layer everywhere).
    pub fn tiny() -> Self {
        Self {
            hidden_size: 32,
            num_attention_heads: 2,
            intermediate_size: 64,
            vocab_size: 120,
            max_position_embeddings: 32,
            num_l_layers: 1,
            num_pano_layers: 1,
            num_x_layers: 1,
            image_feat_size: 16,
            max_action_steps: 20,
            ..Self::default()
        }
    }

    /// Parse and validate a config JSON string.
    pub fn from_json(text: &str) -> Result<Self> {
        let cfg: Self = serde_json::from_str(text).map_err(|e| PolicyError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Read and validate a `config.json` file.
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|source| PolicyError::Io { path: path.to_path_buf(), source })?;
        Self::from_json(&text)
    }

    /// Width of one attention head.
    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.num_attention_heads
    }

    /// REVERIE-style model with objects and `og_head`.
    pub fn has_objects(&self) -> bool {
        self.obj_feat_size > 0
    }

    /// Reject configurations this port cannot run faithfully.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(PolicyError::Config(m));
        if self.hidden_act != "gelu" {
            return bad(format!("hidden_act {:?}: only \"gelu\" (erf) is supported", self.hidden_act));
        }
        if self.num_attention_heads == 0 || !self.hidden_size.is_multiple_of(self.num_attention_heads) {
            return bad(format!(
                "hidden_size {} is not a multiple of num_attention_heads {}",
                self.hidden_size, self.num_attention_heads
            ));
        }
        if self.has_objects() && self.obj_feat_size != self.image_feat_size {
            return bad(format!(
                "obj_feat_size {} != image_feat_size {}: DUET's separate obj_linear is not supported",
                self.obj_feat_size, self.image_feat_size
            ));
        }
        if self.type_vocab_size < 2 {
            return bad("type_vocab_size < 2: the panorama uses token type 1".into());
        }
        Ok(())
    }
}
