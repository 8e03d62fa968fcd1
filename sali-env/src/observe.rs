//! Observation sources: where the simulator's panoramas and views come from — the procedural renderer (with a
//! cache) or a directory of panoramas on disk (`<scan>/<viewpoint>_{rgb,depth,semantic}.png`, depth as 16-bit PNG
//! in units of 0.25 mm like Matterport's, semantics as 8-bit mpcat40 ids, optional 16-bit `_instance.png`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use image::{GrayImage, ImageBuffer, Luma, RgbImage};
use sali_eval::ViewpointRecord;

use crate::error::{EnvError, Result};
use crate::house::House;
use crate::render::{Frame, NUM_VIEWS, PanoramaConfig, Scene, ViewConfig, direction_in_world, view_angles};

/// Depth PNG unit: 0.25 mm, as Matterport's depth images.
pub const DEPTH_UNITS_PER_METRE: f64 = 4000.0;

/// Something that can show the simulator a viewpoint.
pub trait ObservationSource: Send + Sync {
    /// The equirectangular panorama at a viewpoint (heading 0 = +y at the centre column).
    fn panorama(&self, scan: &str, viewpoint: &str) -> Result<Arc<Frame>>;
    /// The 36 discrete views at a viewpoint, index `12·e + h`.
    fn views(&self, scan: &str, viewpoint: &str) -> Result<Arc<Vec<Frame>>>;
}

type Cache<T> = Mutex<HashMap<(String, String), Arc<T>>>;

/// Renders houses on demand and keeps what it rendered.
#[derive(Debug)]
pub struct RenderSource {
    scenes: HashMap<String, Scene>,
    positions: HashMap<String, HashMap<String, [f64; 3]>>,
    panorama_config: PanoramaConfig,
    view_config: ViewConfig,
    panoramas: Cache<Frame>,
    views: Cache<Vec<Frame>>,
}

impl RenderSource {
    /// A source over houses and their connectivity records (camera positions come from the poses).
    pub fn new(
        houses: impl IntoIterator<Item = (House, Vec<ViewpointRecord>)>,
        panorama_config: PanoramaConfig,
        view_config: ViewConfig,
    ) -> Self {
        let mut scenes = HashMap::new();
        let mut positions = HashMap::new();
        for (house, records) in houses {
            positions.insert(house.scan.clone(), records.iter().map(|r| (r.image_id.clone(), r.position())).collect());
            scenes.insert(house.scan.clone(), Scene::new(&house));
        }
        Self { scenes, positions, panorama_config, view_config, panoramas: Mutex::default(), views: Mutex::default() }
    }

    /// Load `houses/<scan>.json` and `connectivity/<scan>_connectivity.json` of a world directory for `scans`.
    pub fn from_world_dir(dir: &Path, scans: &[String], panorama: PanoramaConfig, view: ViewConfig) -> Result<Self> {
        let mut houses = Vec::new();
        for scan in scans {
            let house_path = dir.join("houses").join(format!("{scan}.json"));
            if !house_path.is_file() {
                return Err(EnvError::UnknownScan { scan: scan.clone() });
            }
            let house = House::load(&house_path)?;
            let records = sali_eval::connectivity::read_records(
                &dir.join("connectivity").join(format!("{scan}_connectivity.json")),
            )?;
            houses.push((house, records));
        }
        Ok(Self::new(houses, panorama, view))
    }

    fn locate(&self, scan: &str, viewpoint: &str) -> Result<(&Scene, [f64; 3])> {
        let scene = self.scenes.get(scan).ok_or_else(|| EnvError::UnknownScan { scan: scan.into() })?;
        let position = self
            .positions
            .get(scan)
            .and_then(|p| p.get(viewpoint))
            .ok_or_else(|| EnvError::UnknownViewpoint { scan: scan.into(), viewpoint: viewpoint.into() })?;
        Ok((scene, *position))
    }
}

fn cached<T>(cache: &Cache<T>, key: (String, String), make: impl FnOnce() -> Result<T>) -> Result<Arc<T>> {
    if let Some(hit) = cache.lock().ok().and_then(|c| c.get(&key).cloned()) {
        return Ok(hit);
    }
    let value = Arc::new(make()?);
    if let Ok(mut c) = cache.lock() {
        c.insert(key, value.clone());
    }
    Ok(value)
}

impl ObservationSource for RenderSource {
    fn panorama(&self, scan: &str, viewpoint: &str) -> Result<Arc<Frame>> {
        let (scene, position) = self.locate(scan, viewpoint)?;
        cached(&self.panoramas, (scan.into(), viewpoint.into()), || {
            scene.render_panorama(position, &self.panorama_config)
        })
    }

    fn views(&self, scan: &str, viewpoint: &str) -> Result<Arc<Vec<Frame>>> {
        let (scene, position) = self.locate(scan, viewpoint)?;
        cached(&self.views, (scan.into(), viewpoint.into()), || scene.render_views(position, &self.view_config))
    }
}

/// Reads panoramas from `<dir>/<scan>/<viewpoint>_{rgb,depth,semantic}.png`; views are resampled from them.
#[derive(Debug)]
pub struct DiskSource {
    dir: PathBuf,
    view_config: ViewConfig,
}

impl DiskSource {
    /// A source over `dir`.
    pub fn new(dir: &Path, view_config: ViewConfig) -> Self {
        Self { dir: dir.to_owned(), view_config }
    }

    fn path(&self, scan: &str, viewpoint: &str, kind: &str) -> PathBuf {
        self.dir.join(scan).join(format!("{viewpoint}_{kind}.png"))
    }
}

fn image_error(path: &Path, message: impl Into<String>) -> EnvError {
    EnvError::Image { path: path.to_owned(), message: message.into() }
}

/// The most pixels one byte of PNG can decode to: deflate expands at most 1032:1, and a 1-bit pixel becomes a byte.
const MAX_PIXELS_PER_PNG_BYTE: u64 = 8 * 1032;

fn open_image(path: &Path) -> Result<Vec<u8>> {
    if !path.is_file() {
        return Err(EnvError::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "no such file")));
    }
    crate::error::read_file(path)
}

/// Decode a PNG, refusing a header that claims more pixels than the file's bytes can hold before anything is
/// allocated for them.
fn decode_image(path: &Path, bytes: &[u8]) -> Result<image::DynamicImage> {
    let reader = image::ImageReader::with_format(std::io::Cursor::new(bytes), image::ImageFormat::Png);
    let (width, height) = reader.into_dimensions().map_err(|e| image_error(path, e.to_string()))?;
    if u64::from(width) * u64::from(height) > MAX_PIXELS_PER_PNG_BYTE * bytes.len() as u64 {
        return Err(image_error(
            path,
            format!("a {width}x{height} image cannot be stored in {} bytes of PNG", bytes.len()),
        ));
    }
    image::load_from_memory_with_format(bytes, image::ImageFormat::Png).map_err(|e| image_error(path, e.to_string()))
}

/// Read a panorama written by [`write_panorama_pngs`] (or any RGB / 16-bit depth / 8-bit semantic PNG triple).
pub fn read_panorama_pngs(dir: &Path, scan: &str, viewpoint: &str) -> Result<Frame> {
    let base = dir.join(scan);
    let rgb_path = base.join(format!("{viewpoint}_rgb.png"));
    let depth_path = base.join(format!("{viewpoint}_depth.png"));
    let semantic_path = base.join(format!("{viewpoint}_semantic.png"));
    let instance_path = base.join(format!("{viewpoint}_instance.png"));
    let rgb = open_image(&rgb_path)?;
    let depth = open_image(&depth_path)?;
    let semantic = open_image(&semantic_path)?;
    let instance = if instance_path.is_file() { Some(open_image(&instance_path)?) } else { None };
    panorama_from_png_bytes(
        (&rgb_path, &rgb),
        (&depth_path, &depth),
        (&semantic_path, &semantic),
        instance.as_deref().map(|b| (instance_path.as_path(), b)),
    )
}

/// Decode a panorama from the bytes of its PNGs, each with the path that names it in errors (as
/// [`read_panorama_pngs`]; no instance image gives instance 0 everywhere).
pub fn panorama_from_png_bytes(
    (rgb_path, rgb): (&Path, &[u8]),
    (depth_path, depth): (&Path, &[u8]),
    (semantic_path, semantic): (&Path, &[u8]),
    instance: Option<(&Path, &[u8])>,
) -> Result<Frame> {
    let rgb = match decode_image(rgb_path, rgb)? {
        image::DynamicImage::ImageRgb8(img) => img,
        other => return Err(image_error(rgb_path, format!("expected 8-bit RGB, found {:?}", other.color()))),
    };
    let (width, height) = (rgb.width() as usize, rgb.height() as usize);
    if width != 2 * height {
        return Err(image_error(rgb_path, format!("{width}x{height} is not an equirectangular 2:1 panorama")));
    }
    let depth = match decode_image(depth_path, depth)? {
        image::DynamicImage::ImageLuma16(img) => img,
        other => {
            return Err(image_error(depth_path, format!("expected 16-bit grey depth, found {:?}", other.color())));
        }
    };
    let semantic = match decode_image(semantic_path, semantic)? {
        image::DynamicImage::ImageLuma8(img) => img,
        other => {
            return Err(image_error(
                semantic_path,
                format!("expected 8-bit grey semantics, found {:?}", other.color()),
            ));
        }
    };
    for (path, w, h) in
        [(depth_path, depth.width(), depth.height()), (semantic_path, semantic.width(), semantic.height())]
    {
        if (w as usize, h as usize) != (width, height) {
            return Err(image_error(path, format!("{w}x{h} does not match the RGB panorama's {width}x{height}")));
        }
    }
    let instance = match instance {
        Some((instance_path, bytes)) => match decode_image(instance_path, bytes)? {
            image::DynamicImage::ImageLuma16(img)
                if (img.width() as usize, img.height() as usize) == (width, height) =>
            {
                img.into_raw().into_iter().map(u32::from).collect()
            }
            _ => return Err(image_error(instance_path, "expected a 16-bit grey image of the panorama's size")),
        },
        None => vec![0; width * height],
    };
    Ok(Frame {
        height,
        width,
        rgb: rgb.into_raw(),
        depth: depth.into_raw().into_iter().map(|d| (f64::from(d) / DEPTH_UNITS_PER_METRE) as f32).collect(),
        semantic: semantic.into_raw(),
        instance,
    })
}

/// Write a panorama as the PNG files [`DiskSource`] reads (depth clipped to 16.38 m, instances to 65535).
pub fn write_panorama_pngs(frame: &Frame, dir: &Path, scan: &str, viewpoint: &str) -> Result<()> {
    let base = dir.join(scan);
    std::fs::create_dir_all(&base).map_err(|e| EnvError::io(&base, e))?;
    let (w, h) = (frame.width as u32, frame.height as u32);
    // Encoded in memory, then written through a temporary file: a failed write leaves the previous PNG whole.
    let save = |path: PathBuf, image: image::DynamicImage| -> Result<()> {
        let mut png = Vec::new();
        image
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| image_error(&path, e.to_string()))?;
        crate::error::write_atomically(&path, |w| w.write_all(&png))
    };
    let rgb = RgbImage::from_raw(w, h, frame.rgb.clone())
        .ok_or_else(|| image_error(&base, "RGB buffer has the wrong size"))?;
    let p = base.join(format!("{viewpoint}_rgb.png"));
    save(p, rgb.into())?;
    let depth: Vec<u16> = frame
        .depth
        .iter()
        .map(|&d| (f64::from(d) * DEPTH_UNITS_PER_METRE).round().clamp(0.0, 65535.0) as u16)
        .collect();
    let depth: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_raw(w, h, depth).ok_or_else(|| image_error(&base, "depth buffer has the wrong size"))?;
    let p = base.join(format!("{viewpoint}_depth.png"));
    save(p, depth.into())?;
    let semantic = GrayImage::from_raw(w, h, frame.semantic.clone())
        .ok_or_else(|| image_error(&base, "semantic buffer has the wrong size"))?;
    let p = base.join(format!("{viewpoint}_semantic.png"));
    save(p, semantic.into())?;
    let instance: Vec<u16> = frame.instance.iter().map(|&i| i.min(65535) as u16).collect();
    let instance: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_raw(w, h, instance)
        .ok_or_else(|| image_error(&base, "instance buffer has the wrong size"))?;
    let p = base.join(format!("{viewpoint}_instance.png"));
    save(p, instance.into())
}

/// Resample the 36 discrete views from an equirectangular panorama (nearest pixel).
pub fn views_from_panorama(panorama: &Frame, config: &ViewConfig) -> Vec<Frame> {
    let (w, h) = (config.width, config.height);
    let focal = (h as f64 / 2.0) / (config.vfov_degrees.to_radians() / 2.0).tan();
    (0..NUM_VIEWS)
        .map(|index| {
            let (heading, elevation) = view_angles(index);
            let forward = direction_in_world(heading, elevation);
            let right = [heading.cos(), -heading.sin(), 0.0];
            let up = [-heading.sin() * elevation.sin(), -heading.cos() * elevation.sin(), elevation.cos()];
            let mut frame = Frame {
                height: h,
                width: w,
                rgb: Vec::new(),
                depth: Vec::new(),
                semantic: Vec::new(),
                instance: Vec::new(),
            };
            for y in 0..h {
                let b = (y as f64 + 0.5 - h as f64 / 2.0) / focal;
                for x in 0..w {
                    let a = (x as f64 + 0.5 - w as f64 / 2.0) / focal;
                    let d: [f64; 3] = std::array::from_fn(|k| forward[k] + a * right[k] - b * up[k]);
                    let k = panorama_pixel(panorama, d);
                    frame.rgb.extend_from_slice(&panorama.rgb[3 * k..3 * k + 3]);
                    frame.depth.push(panorama.depth[k]);
                    frame.semantic.push(panorama.semantic[k]);
                    frame.instance.push(panorama.instance[k]);
                }
            }
            frame
        })
        .collect()
}

/// Index of the panorama pixel whose centre direction is nearest to `dir` (any length).
pub fn panorama_pixel(panorama: &Frame, dir: [f64; 3]) -> usize {
    let (w, h) = (panorama.width as f64, panorama.height as f64);
    let heading = dir[0].atan2(dir[1]);
    let polar = dir[2].atan2(dir[0].hypot(dir[1])).mul_add(-1.0, std::f64::consts::FRAC_PI_2);
    let u = ((heading + std::f64::consts::PI) / std::f64::consts::TAU * w).floor().rem_euclid(w) as usize;
    let v = ((polar / std::f64::consts::PI * h).floor().clamp(0.0, h - 1.0)) as usize;
    v * panorama.width + u
}

impl ObservationSource for DiskSource {
    fn panorama(&self, scan: &str, viewpoint: &str) -> Result<Arc<Frame>> {
        if !self.path(scan, viewpoint, "rgb").is_file() {
            if !self.dir.join(scan).is_dir() {
                return Err(EnvError::UnknownScan { scan: scan.into() });
            }
            return Err(EnvError::UnknownViewpoint { scan: scan.into(), viewpoint: viewpoint.into() });
        }
        Ok(Arc::new(read_panorama_pngs(&self.dir, scan, viewpoint)?))
    }

    fn views(&self, scan: &str, viewpoint: &str) -> Result<Arc<Vec<Frame>>> {
        let panorama = self.panorama(scan, viewpoint)?;
        Ok(Arc::new(views_from_panorama(&panorama, &self.view_config)))
    }
}
