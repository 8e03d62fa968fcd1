//! PNG readers and writers for what users have on disk: RGB, Matterport 16-bit depth (0.25 mm units) and 8-bit
//! mpcat40 semantics; plus a writer for a whole [`Guidance`] bundle.

use std::path::{Path, PathBuf};

use image::{DynamicImage, ImageBuffer, ImageFormat, Luma, Rgb};

use crate::cloud::{Channel, PanoFrame};
use crate::error::{ProjectorError, Result};
use crate::geometry::{PanoPose, PanoSize, is_valid_range};
use crate::splat::Guidance;

/// Every file this module writes goes through it (a temporary sibling renamed over the target).
pub use sali_io::write_atomically;

/// Matterport depth PNGs store Euclidean range in 0.25 mm steps: value / 4000 = metres; 0 = no return.
pub const DEPTH_UNITS_PER_M: f64 = 4000.0;

/// A row-major panorama image (`data.len()` = H·W·components).
#[derive(Debug, Clone, PartialEq)]
pub struct PanoImage<T> {
    /// Size.
    pub size: PanoSize,
    /// Pixels, interleaved when there are several components.
    pub data: Vec<T>,
}

/// The most pixels one byte of PNG can decode to: deflate expands at most 1032:1, and a 1-bit pixel becomes a byte.
pub const MAX_PIXELS_PER_PNG_BYTE: u64 = 8 * 1032;

/// The header's `(width, height)`, refused with [`ProjectorError::ImplausibleImage`] when the file is too short to
/// hold that many pixels, so that a forged header never drives a large allocation.
pub fn checked_png_dimensions(path: &Path, bytes: &[u8]) -> Result<(u32, u32)> {
    let image_err = |source| ProjectorError::Image { path: path.to_owned(), source };
    let (width, height) = image::ImageReader::with_format(std::io::Cursor::new(bytes), ImageFormat::Png)
        .into_dimensions()
        .map_err(image_err)?;
    if u64::from(width) * u64::from(height) > MAX_PIXELS_PER_PNG_BYTE * bytes.len() as u64 {
        return Err(ProjectorError::ImplausibleImage { path: path.to_owned(), width, height, file_len: bytes.len() });
    }
    Ok((width, height))
}

fn open(path: &Path) -> Result<(DynamicImage, PanoSize)> {
    let bytes = std::fs::read(path).map_err(|source| ProjectorError::Io { path: path.to_owned(), source })?;
    decode(path, &bytes)
}

fn decode(path: &Path, bytes: &[u8]) -> Result<(DynamicImage, PanoSize)> {
    let (width, height) = checked_png_dimensions(path, bytes)?;
    if width != 2 * height {
        return Err(ProjectorError::NotEquirectangular { path: path.to_owned(), width, height });
    }
    let size = PanoSize::new(height as usize)?;
    let image = image::load_from_memory_with_format(bytes, ImageFormat::Png)
        .map_err(|source| ProjectorError::Image { path: path.to_owned(), source })?;
    if (image.width(), image.height()) != (width, height) {
        return Err(ProjectorError::NotEquirectangular { path: path.to_owned(), width, height });
    }
    Ok((image, size))
}

fn wrong_format(path: &Path, expected: &'static str, image: &DynamicImage) -> ProjectorError {
    ProjectorError::PixelFormat { path: path.to_owned(), expected, found: format!("{:?}", image.color()) }
}

/// Reads an 8-bit RGB (or RGBA, alpha dropped) panorama as interleaved bytes.
pub fn read_rgb_png(path: impl AsRef<Path>) -> Result<PanoImage<u8>> {
    let path = path.as_ref();
    rgb_image(path, open(path)?)
}

/// Decodes the bytes of an RGB panorama PNG, as [`read_rgb_png`] (`path` names it in errors).
pub fn decode_rgb_png(path: &Path, bytes: &[u8]) -> Result<PanoImage<u8>> {
    rgb_image(path, decode(path, bytes)?)
}

/// Decodes the bytes of a depth panorama PNG, as [`read_depth_png`] (`path` names it in errors).
pub fn decode_depth_png(path: &Path, bytes: &[u8]) -> Result<PanoImage<f32>> {
    depth_image(path, decode(path, bytes)?)
}

/// Decodes the bytes of a semantic panorama PNG, as [`read_semantic_png`] (`path` names it in errors).
pub fn decode_semantic_png(path: &Path, bytes: &[u8]) -> Result<PanoImage<u8>> {
    semantic_image(path, decode(path, bytes)?)
}

fn rgb_image(path: &Path, (image, size): (DynamicImage, PanoSize)) -> Result<PanoImage<u8>> {
    let data = match image {
        DynamicImage::ImageRgb8(buf) => buf.into_raw(),
        DynamicImage::ImageRgba8(_) => image.to_rgb8().into_raw(),
        other => return Err(wrong_format(path, "8-bit RGB or RGBA", &other)),
    };
    Ok(PanoImage { size, data })
}

/// Reads a 16-bit grey Matterport depth panorama as metres (0 stays 0 = no return).
pub fn read_depth_png(path: impl AsRef<Path>) -> Result<PanoImage<f32>> {
    let path = path.as_ref();
    depth_image(path, open(path)?)
}

fn depth_image(path: &Path, (image, size): (DynamicImage, PanoSize)) -> Result<PanoImage<f32>> {
    let DynamicImage::ImageLuma16(buf) = image else {
        return Err(wrong_format(path, "16-bit grey (Matterport depth, 0.25 mm units)", &image));
    };
    let data = buf.into_raw().into_iter().map(|d| (f64::from(d) / DEPTH_UNITS_PER_M) as f32).collect();
    Ok(PanoImage { size, data })
}

/// Reads an 8-bit grey semantic panorama (mpcat40 class ids).
pub fn read_semantic_png(path: impl AsRef<Path>) -> Result<PanoImage<u8>> {
    let path = path.as_ref();
    semantic_image(path, open(path)?)
}

fn semantic_image(path: &Path, (image, size): (DynamicImage, PanoSize)) -> Result<PanoImage<u8>> {
    let DynamicImage::ImageLuma8(buf) = image else {
        return Err(wrong_format(path, "8-bit grey (class ids)", &image));
    };
    Ok(PanoImage { size, data: buf.into_raw() })
}

fn check_len(what: &str, size: PanoSize, components: usize, found: usize) -> Result<()> {
    if found == size.pixels() * components {
        Ok(())
    } else {
        Err(ProjectorError::LengthMismatch { what: what.to_owned(), expected: size.pixels() * components, found })
    }
}

fn save<P, C>(path: &Path, buf: Option<ImageBuffer<P, C>>, what: &str, size: PanoSize) -> Result<()>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    let Some(buf) = buf else {
        return Err(ProjectorError::LengthMismatch { what: what.to_owned(), expected: size.pixels(), found: 0 });
    };
    // Encoded in memory, then written through a temporary file: a failed write leaves the previous PNG whole.
    let mut png = Vec::new();
    buf.write_to(&mut std::io::Cursor::new(&mut png), ImageFormat::Png)
        .map_err(|source| ProjectorError::Image { path: path.to_owned(), source })?;
    write_atomically(path, |w| w.write_all(&png)).map_err(|source| ProjectorError::Io { path: path.to_owned(), source })
}

fn dims(size: PanoSize) -> (u32, u32) {
    (size.width() as u32, size.height() as u32)
}

/// Writes interleaved RGB bytes as an 8-bit RGB PNG.
pub fn write_rgb_png(path: impl AsRef<Path>, size: PanoSize, rgb: &[u8]) -> Result<()> {
    check_len("rgb", size, 3, rgb.len())?;
    let (w, h) = dims(size);
    let buf = ImageBuffer::<Rgb<u8>, _>::from_raw(w, h, rgb.to_vec());
    save(path.as_ref(), buf, "rgb", size)
}

/// Writes depth (m) as a 16-bit Matterport depth PNG: round(m · 4000); invalid depth (not finite, ≤ 0, ≥ 10 m)
/// is written as 0.
pub fn write_depth_png(path: impl AsRef<Path>, size: PanoSize, depth_m: &[f32]) -> Result<()> {
    check_len("depth", size, 1, depth_m.len())?;
    let data: Vec<u16> = depth_m
        .iter()
        .map(|&d| {
            let d = f64::from(d);
            if is_valid_range(d) { (d * DEPTH_UNITS_PER_M).round() as u16 } else { 0 }
        })
        .collect();
    let (w, h) = dims(size);
    save(path.as_ref(), ImageBuffer::<Luma<u16>, _>::from_raw(w, h, data), "depth", size)
}

/// Writes class ids as an 8-bit grey PNG.
pub fn write_semantic_png(path: impl AsRef<Path>, size: PanoSize, semantic: &[u8]) -> Result<()> {
    check_len("semantic", size, 1, semantic.len())?;
    let (w, h) = dims(size);
    let buf = ImageBuffer::<Luma<u8>, _>::from_raw(w, h, semantic.to_vec());
    save(path.as_ref(), buf, "semantic", size)
}

/// Writes a mask as an 8-bit grey PNG (255 = true).
pub fn write_mask_png(path: impl AsRef<Path>, size: PanoSize, mask: &[bool]) -> Result<()> {
    check_len("mask", size, 1, mask.len())?;
    let (w, h) = dims(size);
    let data: Vec<u8> = mask.iter().map(|&m| if m { 255 } else { 0 }).collect();
    save(path.as_ref(), ImageBuffer::<Luma<u8>, _>::from_raw(w, h, data), "mask", size)
}

/// The files of one frame on disk.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FramePaths {
    /// 16-bit depth PNG (required).
    pub depth: PathBuf,
    /// 8-bit semantic PNG; without it every valid pixel gets class 1 (wall) so it is still projected.
    pub semantic: Option<PathBuf>,
    /// RGB PNG, attached as the [`crate::RGB`] channel.
    pub rgb: Option<PathBuf>,
}

/// Reads a frame's PNGs; all must have the same size.
pub fn read_frame(paths: &FramePaths, pose: PanoPose) -> Result<PanoFrame> {
    let depth = read_depth_png(&paths.depth)?;
    let same_size = |path: &Path, size: PanoSize| {
        if size == depth.size {
            Ok(())
        } else {
            Err(ProjectorError::SizeMismatch {
                path: path.to_owned(),
                expected_height: depth.size.height(),
                found_height: size.height(),
            })
        }
    };
    let semantic = match &paths.semantic {
        Some(path) => {
            let s = read_semantic_png(path)?;
            same_size(path, s.size)?;
            s.data
        }
        None => vec![1; depth.size.pixels()],
    };
    let mut frame = PanoFrame::new(depth.size, pose, depth.data, semantic)?;
    if let Some(path) = &paths.rgb {
        let rgb = read_rgb_png(path)?;
        same_size(path, rgb.size)?;
        frame = frame.with_channel(Channel::rgb(rgb.data))?;
    }
    Ok(frame)
}

/// Writes `rgb.png` (when the guidance has RGB), `depth.png`, `semantic.png` and `mask.png` into `dir`
/// (created if missing); returns the paths written.
pub fn write_guidance(dir: impl AsRef<Path>, guidance: &Guidance) -> Result<Vec<PathBuf>> {
    let dir = dir.as_ref();
    std::fs::create_dir_all(dir).map_err(|source| ProjectorError::Io { path: dir.to_owned(), source })?;
    let size = guidance.size();
    let mut written = Vec::new();
    if let Some(rgb) = guidance.rgb() {
        let path = dir.join("rgb.png");
        write_rgb_png(&path, size, rgb)?;
        written.push(path);
    }
    let path = dir.join("depth.png");
    write_depth_png(&path, size, guidance.depth_m())?;
    written.push(path);
    let path = dir.join("semantic.png");
    write_semantic_png(&path, size, guidance.semantic())?;
    written.push(path);
    let path = dir.join("mask.png");
    write_mask_png(&path, size, guidance.valid())?;
    written.push(path);
    Ok(written)
}
