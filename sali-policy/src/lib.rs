//! DUET-compatible navigation policy in candle over safetensors weights, with SALI imagination fusion.
//!
//! The crate runs DUET's `GlocalTextPathNavCMT` (language, panorama and navigation modes) from weights
//! under DUET's own key names, reproducing PyTorch's numbers, and adds SALI's imagination nodes to the
//! global branch with γ-weighted score fusion (paper §3.1.2). It does not build the graph-side inputs
//! (that is `sali-graph`). Weights loaded as `candle_core::Var`s ([`Weights::trainable_from_safetensors`],
//! [`Weights::from_vars`]) run the same modules on differentiable candle ops ([`Backend::Autograd`]);
//! [`pretrain`] holds DUET's pre-training heads and losses and the imitation loss. [`ViewEncoder`] is the
//! small CNN that turns a view's RGB + depth into the image features (with its pre-training heads), and
//! [`FeatureFile`] the memory-mapped per-world feature file. [`duet`] groups the tooling around DUET itself
//! (checkpoint converter, reference folders, parity checks). Training loops live elsewhere.
//!
//! ```
//! use candle_core::Device;
//! use sali_policy::{Config, GlocalTextPathNavCMT, Weights};
//! let cfg = Config::tiny();
//! let weights = Weights::random(7, 0.02, &Device::Cpu);
//! let model = GlocalTextPathNavCMT::load(weights.root(), &cfg)?;
//! assert_eq!(model.config().hidden_size, 32);
//! # Ok::<(), sali_policy::PolicyError>(())
//! ```

mod attention;
mod config;
mod cross;
pub mod duet;
mod error;
mod features;
mod fusion;
#[doc(hidden)]
pub mod fuzzing;
// Public for the crate's own benches only (its packed-weight kernel timed alone).
#[doc(hidden)]
pub mod kernel;
mod language;
mod model;
mod nn;
mod panorama;
pub mod pretrain;
mod sali;
mod tokenizer;
mod view_encoder;
mod weights;

pub use config::Config;
pub use error::{PolicyError, Result};
pub use features::{FEATURE_VERSION, FeatureFile, FeatureWriter, ObjectFeatures, ObjectRecord, VIEWS_PER_VIEWPOINT};
pub use model::{GlocalTextPathNavCMT, NavigationInputs, NavigationOutputs, TextContext};
pub use panorama::{PanoramaInputs, PanoramaOutputs};
pub use sali::{Gamma, ImaginationInputs, SaliConfig, SaliOutputs, SaliPolicy, sali_init_from_duet};
pub use sali_io::write_atomically;
pub use tokenizer::{BertTokenizer, DUET_MAX_INSTR_LEN};
pub use view_encoder::{
    INPUT_CHANNELS, PixelBox, ViewEncoder, ViewEncoderConfig, ViewEncoderPretraining, ViewPixels, ViewTargets,
    parameter_count, views_tensor,
};
pub use weights::{Backend, Init, Vb, Weights, expected_keys, read_safetensors_metadata};
