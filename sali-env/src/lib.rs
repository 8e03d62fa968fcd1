//! Discrete VLN simulator and a procedural Matterport-format world (houses, renderer, episodes, writer).

pub mod bboxes;
pub mod episodes;
pub mod error;
pub mod house;
pub mod navgraph;
pub mod observe;
pub mod priors;
pub mod render;
pub mod semantics;
pub mod simulator;
pub mod stats;
pub mod world;

pub use error::{EnvError, Result};
pub use house::{House, HouseConfig};
