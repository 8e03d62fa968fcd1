//! Discrete VLN simulator and a procedural Matterport-format world (houses, renderer, episodes, writer).

pub mod episodes;
pub mod error;
pub mod house;
pub mod navgraph;
pub mod priors;
pub mod render;
pub mod semantics;

pub use error::{EnvError, Result};
pub use house::{House, HouseConfig};
