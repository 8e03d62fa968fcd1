//! Training loops for SALI's models on procedural worlds, starting with the view encoder, and the per-world
//! feature files the policy reads.
//!
//! * [`WorldViews`] opens a world directory (graphs, scenes, houses) and renders views with their free targets
//!   (semantic histogram, objects in view, room type) on demand; [`ViewBatches`] draws seeded, deterministic
//!   batches from a split's houses.
//! * [`train_view_encoder`] pre-trains `sali_policy::ViewEncoderPretraining` with candle autograd and AdamW,
//!   keeping the checkpoint with the best validation loss (val_unseen houses), with a JSONL log, a progress bar
//!   and a manifest (seed, config, command, commit, metrics); outputs appear atomically.
//! * [`StructureBatches`] turns `sali_env::ImaginationSamples` into seeded pairs for the imagination
//!   models (history splatted into the next viewpoint, augmented; the panorama there and its room as targets);
//!   [`WaypointBatches`] pairs a viewpoint's RGB-D panorama with CWP's heatmap of its graph neighbours;
//!   [`train_inpaint`], [`train_room_type`] and [`train_waypoint`] train `sali-imagine`'s models the same way;
//!   [`SpadeBatches`] adds the history's colour, and [`train_spade`] trains the SPADE generator against a
//!   discriminator (hinge GAN, feature matching, L1, a perceptual term on the view encoder, an EMA).
//! * [`imagine_quality`] scores the trained imagination models ([`ImagineWeights`]) on held-out houses along R2R
//!   paths, one and two steps ahead, beside the projection and copy baselines (paper Fig. 6).
//! * [`extract_features`] runs a trained encoder over every viewpoint of a world (36 views + REVERIE object
//!   crops) into one `sali_policy::FeatureFile`.
//! * [`PolicyData`] builds DUET's pre-training batches (MLM, MRC, SAP, OG) from a world's annotated paths and its
//!   feature file; [`pretrain_policy`] pre-trains `sali_policy::pretrain::GlocalTextPathCmtPreTraining` on them
//!   with DUET's task sampling, optimiser and schedule, keeping the best checkpoint by validation SAP accuracy.
//! * [`finetune_policy`] fine-tunes the navigation policy as DUET does (DAgger: a teacher and a sampled rollout
//!   per iteration through `sali-agent`'s own driver, gradients through every step's stored node embeddings),
//!   keeping the checkpoint with the best SR + SPL of the agent on a validation split ([`PolicyWorld`]).
//!
//! Models, their keys and losses live in `sali-policy`; this crate holds data, loops and outputs.

mod checkpoint;
mod curves;
mod error;
mod features;
mod imagine_data;
mod imagine_quality;
mod imagine_training;
mod imagine_weights;
mod optim;
mod perceptual;
mod policy_data;
mod policy_finetune;
mod policy_pretrain;
mod policy_rollout;
mod sali_finetune;
mod spade_data;
mod spade_training;
mod view_data;
mod view_training;

pub use checkpoint::{Manifest, Provenance, load_manifest, save_tensors};
pub use curves::{CURVES_FILE, Curves, LogKeys, Series, font_available, read_log_curves, write_curves};
pub use error::{Result, TrainError};
pub use features::{FeatureConfig, FeatureStats, extract_features, read_bboxes};
pub use imagine_data::{
    StructureBatch, StructureBatches, StructureDataConfig, StructurePair, WaypointBatch, WaypointBatches,
    WaypointDataConfig, WaypointSample, pano_frame, rgbd_planar, splat_history, splat_history_rgb, target_structure,
};
pub use imagine_quality::{
    ExampleMeta, ImageMetrics, PSNR_CAP_DB, Panorama, QualityConfig, QualityExample, QualityReport, WaypointMetrics,
    WaypointReport, example_for, imagine_quality, mean_neighbour_distance, score,
};
pub use imagine_training::{
    ImagineReport, ImagineStep, InpaintTrainConfig, RoomTrainConfig, Schedule, WaypointTrainConfig, train_inpaint,
    train_room_type, train_waypoint,
};
pub use imagine_weights::{IMAGINE_MODELS, ImagineWeights, WeightsProblem, world_object_weights};
pub use perceptual::{EncoderPerceptual, LAYER_WEIGHTS, PerceptualBatch};
pub use policy_data::{MlmVocab, PolicyData, PolicyDataConfig};
pub use policy_finetune::{
    AgentValidation, FinetuneRecord, POLICY_CONFIG_FILE, POLICY_WEIGHTS_FILE, PolicyFinetuneConfig,
    PolicyFinetuneInputs, PolicyFinetuneReport, PolicyWorld, finetune_policy, load_pretrained, navigation_model,
    pretraining_run, spread_episodes,
};
pub use policy_pretrain::{
    PolicyPretrainConfig, PolicyPretrainInputs, PolicyPretrainReport, PolicyStepRecord, SapValidation, pretrain_policy,
};
pub use sali_finetune::{
    SALI_TRAINED, SaliFinetuneConfig, SaliFinetuneInputs, SaliFinetuneReport, finetune_sali, load_policy_dir,
};
pub use spade_data::{SpadeBatch, SpadeBatches, SpadeDataConfig, SpadePair};
pub use spade_training::{SpadeTrainConfig, train_spade};
pub use view_data::{ViewBatch, ViewBatches, ViewDataConfig, WorldViews};
pub use view_training::{
    CHECKPOINT_FILE, LOG_FILE, MANIFEST_FILE, StepRecord, TrainReport, ViewTrainConfig, train_view_encoder,
};
