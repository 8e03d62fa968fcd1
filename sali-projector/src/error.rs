//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong in `sali-projector`; each variant names the item at fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ProjectorError {
    /// A panorama height of zero, or one so large that a pixel index does not fit in `u32`.
    #[error("invalid panorama height {height}: need 1 ≤ H and 2·H² < 2^32")]
    InvalidSize {
        /// The height that was asked for.
        height: usize,
    },
    /// A buffer whose length does not match the panorama or point count it belongs to.
    #[error("{what}: expected {expected} values, found {found}")]
    LengthMismatch {
        /// Which buffer (e.g. `depth`, `channel "rgb"`).
        what: String,
        /// The length implied by the panorama size or the point count.
        expected: usize,
        /// The length that was passed.
        found: usize,
    },
    /// A pose with a NaN or infinite position or heading.
    #[error("non-finite pose: position ({x}, {y}, {z}), heading {heading_rad} rad")]
    NonFinitePose {
        /// Position x (m).
        x: f64,
        /// Position y (m).
        y: f64,
        /// Position z (m).
        z: f64,
        /// Heading (rad).
        heading_rad: f64,
    },
    /// A point with a NaN or infinite coordinate passed to [`crate::PointCloud::from_points`].
    #[error("point {index} is not finite")]
    NonFinitePoint {
        /// Index of the offending point.
        index: usize,
    },
    /// More points in one splat than the z-buffer's tie-break key can index.
    #[error("{points} points in one splat tier; at most {max} are supported")]
    TooManyPoints {
        /// Number of points that were passed.
        points: usize,
        /// The supported maximum.
        max: usize,
    },
    /// Clouds splatted together must carry the same attribute channels (name, type, components).
    #[error("attribute channels differ between clouds: {expected} vs {found}")]
    ChannelMismatch {
        /// Channel layout of the first cloud.
        expected: String,
        /// Channel layout of the cloud that differs.
        found: String,
    },
    /// Two channels with the same name on one frame or cloud.
    #[error("channel \"{name}\" given twice")]
    DuplicateChannel {
        /// The repeated name.
        name: String,
    },
    /// A semantic class id outside `0..num_classes` while building the one-hot structural map.
    #[error("class id {class} at pixel (u={u}, v={v}) is outside 0..{num_classes}")]
    ClassOutOfRange {
        /// The class id found.
        class: u8,
        /// Column.
        u: usize,
        /// Row.
        v: usize,
        /// Number of classes of the one-hot map.
        num_classes: usize,
    },
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The PNG codec failed on a file.
    #[error("{}: {source}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: image::ImageError,
    },
    /// An image whose header claims more pixels than its compressed bytes can hold (checked before decoding).
    #[error("{}: a {width}×{height} image cannot be stored in {file_len} bytes of PNG", path.display())]
    ImplausibleImage {
        /// The file.
        path: PathBuf,
        /// The width the header claims.
        width: u32,
        /// The height the header claims.
        height: u32,
        /// The length of the file.
        file_len: usize,
    },
    /// An image file whose width is not twice its height.
    #[error("{}: {width}×{height} is not an equirectangular H×2H panorama", path.display())]
    NotEquirectangular {
        /// The file.
        path: PathBuf,
        /// Its width.
        width: u32,
        /// Its height.
        height: u32,
    },
    /// An image file with the wrong pixel format (e.g. 8-bit depth).
    #[error("{}: expected {expected} pixels, found {found}", path.display())]
    PixelFormat {
        /// The file.
        path: PathBuf,
        /// What the reader needs.
        expected: &'static str,
        /// What the file holds.
        found: String,
    },
    /// Images of one frame (depth, semantics, RGB) with different sizes.
    #[error("{}: size {found_height}×{} differs from the frame's {expected_height}×{}", path.display(), 2 * found_height, 2 * expected_height)]
    SizeMismatch {
        /// The file.
        path: PathBuf,
        /// Height of the frame.
        expected_height: usize,
        /// Height of this file.
        found_height: usize,
    },
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, ProjectorError>;
