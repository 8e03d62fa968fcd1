//! Depth-to-point-cloud reprojection between equirectangular panoramas (Pathdreamer geometry, any heading).
//!
//! SALI imagines unseen places by moving what it has seen: history depth panoramas become world-frame points
//! ([`PanoFrame::unproject`]), which are z-buffered into the panorama of a pose the agent has not visited
//! ([`History::render`], [`splat`]). The result, a [`Guidance`] bundle (depth, semantics, RGB and any other
//! channel, a validity mask, and the structure generator's one-hot input), is what the imagination models fill.
//!
//! The math is Pathdreamer's (`IMAGINE_SPEC.md` §2): H × 2H panoramas whose centre column looks along the pano's
//! heading, depth as Euclidean range in metres with no return at 0 or ≥ 10 m, nearest range wins and among
//! points within 0.1 m of the front the larger class id wins. Extensions: panoramas may face any Matterport
//! heading; RGB and other channels follow the winning point (Pathdreamer takes a per-channel maximum); empty
//! pixels are masked rather than collected in Pathdreamer's pixel-(0,0) bucket; imagined frames only fill pixels
//! no real point reached. The crate does no IO except the PNG helpers in [`io`].
//!
//! For speed, keep a [`Splatter`] (scratch buffers and pixel tables) and a [`Guidance`] across calls
//! ([`History::render_into`]): fresh pages cost about as much as the projection itself. [`History::push_frame`]
//! takes the frame by value or as an `Arc` and keeps it as pixels; the splat unprojects it on the fly.
//!
//! ```
//! use nalgebra::Point3;
//! use sali_projector::{BoxRoom, FrameKind, History, PanoPose, PanoSize, Splatter, Threads};
//!
//! let size = PanoSize::new(32)?;
//! let room = BoxRoom::new(Point3::new(-3.0, -2.0, 0.0), Point3::new(3.0, 4.0, 2.8));
//! let seen = room.render(size, PanoPose::new(Point3::new(0.0, 0.0, 1.5), 0.0)?)?;
//! let mut history = History::new(2);
//! history.push_frame(FrameKind::Real, seen)?;
//! let target = PanoPose::new(Point3::new(0.5, 1.0, 1.5), 0.3)?;
//! let guidance = history.render(&target, &mut Splatter::new(size), Threads::Single)?;
//! assert!(guidance.valid().iter().filter(|&&v| v).count() > size.pixels() / 2);
//! # Ok::<(), sali_projector::ProjectorError>(())
//! ```

mod cloud;
mod error;
mod geometry;
pub mod io;
mod splat;
mod synthetic;

pub use cloud::{Channel, ChannelData, INSTANCE, PanoFrame, PointCloud, RGB};
pub use error::{ProjectorError, Result};
pub use geometry::{
    ContinuousPixel, DEPTH_SCALE_M, PanoPose, PanoSize, PixelLocator, TargetPixel, Z_TOLERANCE_M, is_valid_range,
};
pub use splat::{FrameKind, Guidance, History, MAX_POINTS_PER_TIER, Splatter, splat};
pub use synthetic::{Block, BoxRoom, RayHit};

/// How much of the machine a call may use; both give bit-identical results.
///
/// The default is `Single`: with rayon only the pixel lookup runs in parallel (the z-buffer passes are sequential
/// scatters), so a second core helps one splat less than it helps a second splat run beside it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Threads {
    /// On the calling thread.
    #[default]
    Single,
    /// On rayon's global pool.
    Rayon,
}
