//! SALI's imagination models — inpaint, room-type, SPADE and waypoint — in candle over safetensors, with their losses and quality metrics.
//!
//! Each model is a config struct plus `load(vb, cfg)` / `forward`. The same code runs training (a
//! [`trainable_vb`] over a `candle_nn::VarMap`, seeded, with autograd) and inference (the same keys from a
//! safetensors file, [`safetensors_vb`]). Panoramas are equirectangular H × 2H, world-aligned as Pathdreamer's
//! (centre column = the panorama's heading, row 0 straight up); the default size is 64 × 128.
//!
//! * [`Inpainter`] (structure generator): [`structure_input`] (one-hot projected semantics, depth / 10 m,
//!   validity, noise) → U-Net with skips → `σ·C_S(X) + (1 − σ)·C_F(X)` → semantic logits + depth;
//!   [`inpaint_loss`] = λ·CE + (1 − λ)·L1; [`augment`] masks and rolls training pairs from a seed.
//! * [`RoomTypeModel`]: semantics and depth encoders → room-type logits; [`refine`] = `e · (1 + w[room])` with
//!   the world's [`ObjectWeights`] passed in as data; [`room_loss`].
//! * [`SpadeGenerator`] (+ training-only [`Discriminator`]): Multi-SPADE generator conditioned on imagined
//!   structure and projected RGB; hinge GAN, discriminator feature matching, L1 and a [`PerceptualFeatures`]
//!   hook ([`generator_loss`], [`discriminator_loss`]).
//! * [`WaypointModel`]: RGB-D → 120 × 12 heatmap; [`heatmap_to_waypoints`] is CWP's softmax + wrap + NMS;
//!   [`gt_heatmap`] is CWP's training target; [`waypoint_loss`] its MSE.
//! * [`quality`]: PSNR, Pearson, semantic accuracy, mIoU, depth MAE over all pixels or a mask; CWP's waypoint
//!   metrics.
//!
//! ```
//! use candle_core::Device;
//! use candle_nn::VarMap;
//! use sali_imagine::{InpaintConfig, Inpainter, Structure, structure_input, trainable_vb};
//!
//! let cfg = InpaintConfig::tiny();
//! let varmap = VarMap::new();
//! let model = Inpainter::load(trainable_vb(&varmap, 7, &Device::Cpu), &cfg)?;
//! let n = cfg.height * 2 * cfg.height;
//! let guidance = Structure::new(cfg.height, vec![1; n], vec![2.0; n], vec![true; n])?;
//! let out = model.forward(&structure_input(&[guidance], &cfg, 0, &Device::Cpu)?)?;
//! assert_eq!(out.logits.dims(), &[1, cfg.classes, cfg.height, 2 * cfg.height]);
//! # Ok::<(), sali_imagine::ImagineError>(())
//! ```

mod error;
#[doc(hidden)]
pub mod fuzzing;
mod inpaint;
mod nn;
pub mod quality;
mod room;
mod spade;
mod tree;
mod waypoint;

pub use error::{ImagineError, Result};
pub use inpaint::{
    AugmentConfig, DEPTH_SCALE_M, InpaintConfig, InpaintLoss, InpaintOutput, Inpainter, Structure, augment,
    inpaint_loss, structure_input, structure_targets,
};
pub use nn::{conv_im2col, parameter_count, safetensors_vb, tensors_vb, trainable_vb};
pub use room::{ObjectWeights, RoomConfig, RoomTypeModel, argmax_classes, refine, room_loss};
pub use spade::{
    Conditioning, Discriminator, DiscriminatorConfig, GeneratorLoss, GeneratorLossWeights, PerceptualFeatures,
    SpadeConfig, SpadeGenerator, discriminator_loss, generator_loss,
};
pub use tree::{
    ImaginationModels, ImaginationTree, ImaginedNode, ImaginedPano, RoomRefinement, TreeConfig, WaypointSource,
    rgbd_tensor,
};
pub use waypoint::{
    ANGLE_BINS, DIST_BINS, GtHeatmap, HEATMAP_OFFSET, NmsConfig, OutOfRange, RowDivision, SECTORS, Waypoint,
    WaypointConfig, WaypointModel, gt_bins, gt_heatmap, heatmap_to_waypoints, nms, softmax_flat, waypoint_loss,
};
