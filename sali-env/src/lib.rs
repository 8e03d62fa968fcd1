//! Discrete VLN simulator and a procedural Matterport-format world (houses, renderer, episodes, writer).
//!
//! Matterport3D images are licensed, so `sali-env` builds its own houses in the official formats: seeded floor plans
//! of typed rooms furnished by room-type priors ([`house`], [`priors`]), navigation graphs written as Matterport
//! connectivity ([`navgraph`]), ray-cast panoramas and the 36 DUET views with RGB, depth, mpcat40 semantics and
//! instance ids ([`render`]), R2R / REVERIE episodes with generated instructions and `BBoxes.json` ([`episodes`],
//! [`language`], [`bboxes`]), and the dataset writer ([`world`]). Floor plans follow room-adjacency priors
//! ([`adjacency`]; measured by [`plan_stats`]). The [`simulator`] runs episodes over any scan graph (procedural or
//! real) with observations from the renderer or from panoramas on disk ([`observe`]); [`stream`] renders training
//! data (panoramas, views, imagination samples) on demand, deterministically by seed. It trains nothing and
//! scores nothing: metrics live in `sali-eval`, whose types it reads and writes.
//!
//! ```
//! use sali_env::house::{House, HouseConfig};
//! use sali_env::navgraph::{GraphConfig, NavGraph};
//! use sali_env::render::{PanoramaConfig, Scene};
//!
//! let house = House::generate("DocScan0001", 1, &HouseConfig::default())?;
//! let graph = NavGraph::build(&house, 1, &GraphConfig::default())?;
//! let panorama = Scene::new(&house).render_panorama(graph.viewpoints[0].position, &PanoramaConfig { height: 32 })?;
//! assert_eq!((panorama.height, panorama.width), (32, 64));
//! assert!(panorama.semantic.contains(&sali_env::semantics::class::FLOOR));
//! # Ok::<(), sali_env::EnvError>(())
//! ```

pub mod adjacency;
pub mod bboxes;
pub mod episodes;
pub mod error;
mod floorplan;
mod furnish;
pub mod house;
pub mod language;
pub mod navgraph;
pub mod observe;
pub mod plan_stats;
pub mod priors;
pub mod render;
pub mod semantics;
pub mod simulator;
pub mod stats;
pub mod stream;
pub mod world;

pub use error::{EnvError, Result, write_atomically};
pub use house::{House, HouseConfig};
