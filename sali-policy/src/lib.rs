//! DUET-compatible navigation policy in candle over safetensors weights, with SALI imagination fusion.
//!
//! The crate runs DUET's `GlocalTextPathNavCMT` (language, panorama and navigation modes) from weights
//! under DUET's own key names, reproducing PyTorch's numbers, and adds SALI's imagination nodes to the
//! global branch with γ-weighted score fusion (paper §3.1.2). It does not build the graph-side inputs
//! (that is `sali-graph`). Weights loaded as `candle_core::Var`s ([`Weights::trainable_from_safetensors`],
//! [`Weights::from_vars`]) run the same modules on differentiable candle ops ([`Backend::Autograd`]);
//! [`pretrain`] holds DUET's pre-training heads and losses and the imitation loss. [`view_encoder`] is the
//! small CNN that turns a view's RGB + depth into the image features (with its pre-training heads), and
//! [`features`] the memory-mapped per-world feature file. Training loops live elsewhere.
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

pub mod attention;
pub mod checkpoint;
pub mod config;
pub mod cross;
pub mod error;
pub mod features;
pub mod fusion;
#[doc(hidden)]
pub mod fuzzing;
pub mod kernel;
pub mod language;
pub mod model;
pub mod nn;
pub mod panorama;
pub mod parity;
pub mod pretrain;
pub mod reference;
pub mod sali;
pub mod synthetic;
pub mod tokenizer;
pub mod view_encoder;
pub mod weights;

pub use config::Config;
pub use error::{PolicyError, Result};
pub use features::{FeatureFile, FeatureWriter, ObjectFeatures, ObjectRecord};
pub use model::{GlocalTextPathNavCMT, NavigationInputs, NavigationOutputs, TextContext};
pub use panorama::{PanoramaInputs, PanoramaOutputs};
pub use sali::{Gamma, ImaginationInputs, SaliConfig, SaliOutputs, SaliPolicy};
pub use view_encoder::{ViewEncoder, ViewEncoderConfig, ViewEncoderPretraining, ViewPixels, ViewTargets};
pub use weights::{Backend, Init, Vb, Weights};
