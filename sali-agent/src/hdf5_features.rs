//! DUET's own feature files behind [`FeatureSource`]: the HDF5 view features (`{scan}_{viewpoint}` → `[36, D]`,
//! `R2R/features/pth_vit_base_patch16_224_imagenet.hdf5`) and REVERIE's object features
//! (`obj.avg.top3.min80_…hdf5`: `[n_obj, D]` with attributes `obj_ids`, `directions`, `sizes`).
//!
//! Read as DUET's `ImageFeaturesDB` / `ObjectFeatureDB` read them: view rows sliced to the model's
//! `image_feat_size` (`f[key][...][:, :image_feat_size]`, so a wider file is cut, a narrower one refused), object
//! rows to `obj_feat_size`, a viewpoint without an object key has no objects, at most `max_objects` objects
//! (`None` at test time = all). The decoder is `hdf5-reader` (pure Rust, memory-mapped): opening parses only the
//! superblock, and each key's dataset is found and read when the loop first asks for it, then cached, so a
//! file of several GB costs what the episodes visit. Bad input is a [`Hdf5FeatureError`] naming the file and the
//! dataset (a missing key names the scan and the viewpoint).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use hdf5_reader::{Dataset, Datatype, Hdf5File};

use crate::error::Result;
use crate::features::{Cache, FeatureSource, ObjectFeature, ViewpointFeatures, box_fts};

/// What went wrong reading a DUET feature file.
#[derive(Debug, thiserror::Error)]
pub enum Hdf5FeatureError {
    /// The file could not be opened as HDF5.
    #[error("{path}: not a readable HDF5 file: {message}")]
    Open {
        /// The file.
        path: PathBuf,
        /// The decoder's reason.
        message: String,
    },
    /// The view-feature file has no dataset for this viewpoint.
    #[error("{path}: no view features for scan {scan}, viewpoint {viewpoint} (dataset `{scan}_{viewpoint}`)")]
    MissingKey {
        /// The file.
        path: PathBuf,
        /// Scan id.
        scan: String,
        /// Viewpoint id.
        viewpoint: String,
    },
    /// A dataset or attribute of the wrong shape.
    #[error("{path}: dataset `{dataset}`{what}: shape {found:?}, expected {expected}")]
    Shape {
        /// The file.
        path: PathBuf,
        /// The dataset.
        dataset: String,
        /// `""` for the dataset itself, ` attribute NAME` for an attribute.
        what: String,
        /// The shape found.
        found: Vec<u64>,
        /// What was expected.
        expected: String,
    },
    /// A dataset or attribute of a type DUET's reader does not turn into float32 (or strings for `obj_ids`).
    #[error("{path}: dataset `{dataset}`{what}: datatype {found}, expected {expected}")]
    Dtype {
        /// The file.
        path: PathBuf,
        /// The dataset.
        dataset: String,
        /// `""` or ` attribute NAME`.
        what: String,
        /// The datatype found.
        found: String,
        /// What was expected.
        expected: &'static str,
    },
    /// The decoder failed on a dataset that exists (truncated or corrupt file, missing attribute).
    #[error("{path}: dataset `{dataset}`: {message}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The dataset.
        dataset: String,
        /// The decoder's reason.
        message: String,
    },
    /// A configuration the trait cannot serve.
    #[error("feature files: {0}")]
    Config(String),
}

impl From<Hdf5FeatureError> for crate::error::AgentError {
    fn from(e: Hdf5FeatureError) -> Self {
        crate::error::AgentError::Hdf5(Box::new(e))
    }
}

/// Where the files are and how DUET's readers were configured.
#[derive(Debug, Clone, PartialEq)]
pub struct Hdf5FeatureConfig {
    /// The view-feature file (`[36, ≥ image_feat_size]` per key).
    pub views: PathBuf,
    /// REVERIE's object-feature file, if the model has an object head.
    pub objects: Option<PathBuf>,
    /// The model's `image_feat_size`: view rows are sliced to it.
    pub image_feat_size: usize,
    /// The model's `obj_feat_size`: object rows are sliced to it (must equal `image_feat_size`, the width
    /// [`FeatureSource`] serves both at).
    pub obj_feat_size: usize,
    /// DUET's `max_objects` (`None` = all, as its val/test envs).
    pub max_objects: Option<usize>,
}

/// One open HDF5 file and its path (for messages).
struct File {
    path: PathBuf,
    file: Hdf5File,
}

impl std::fmt::Debug for File {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Hdf5({})", self.path.display())
    }
}

impl File {
    fn open(path: &Path) -> std::result::Result<Self, Hdf5FeatureError> {
        let file = Hdf5File::open(path)
            .map_err(|e| Hdf5FeatureError::Open { path: path.to_path_buf(), message: e.to_string() })?;
        Ok(Self { path: path.to_path_buf(), file })
    }

    /// The dataset `key`, or `None` when the file has no such key.
    fn dataset(&self, key: &str) -> std::result::Result<Option<Dataset>, Hdf5FeatureError> {
        match self.file.dataset(key) {
            Ok(d) => Ok(Some(d)),
            Err(e) if is_not_found(&e) => Ok(None),
            Err(e) => Err(self.read_err(key, e.to_string())),
        }
    }

    fn read_err(&self, dataset: &str, message: String) -> Hdf5FeatureError {
        Hdf5FeatureError::Read { path: self.path.clone(), dataset: dataset.into(), message }
    }

    fn shape_err(&self, dataset: &str, what: &str, found: &[u64], expected: String) -> Hdf5FeatureError {
        Hdf5FeatureError::Shape {
            path: self.path.clone(),
            dataset: dataset.into(),
            what: what.into(),
            found: found.to_vec(),
            expected,
        }
    }

    fn dtype_err(&self, dataset: &str, what: &str, found: &Datatype, expected: &'static str) -> Hdf5FeatureError {
        Hdf5FeatureError::Dtype {
            path: self.path.clone(),
            dataset: dataset.into(),
            what: what.into(),
            found: format!("{found:?}"),
            expected,
        }
    }

    /// A `[rows, ≥ width]` float dataset, row-major, each row cut to `width` (DUET's `[:, :width]`, then
    /// `astype(float32)`). `rows = None` accepts any row count.
    fn matrix(
        &self,
        key: &str,
        d: &Dataset,
        rows: Option<usize>,
        width: usize,
    ) -> std::result::Result<(usize, Vec<f32>), Hdf5FeatureError> {
        let shape = d.shape().to_vec();
        let expected = || match rows {
            Some(r) => format!("[{r}, >= {width}]"),
            None => format!("[n, >= {width}]"),
        };
        let [n, cols] = shape[..] else { return Err(self.shape_err(key, "", &shape, expected())) };
        let (n, cols) = (n as usize, cols as usize);
        if rows.is_some_and(|r| r != n) || cols < width {
            return Err(self.shape_err(key, "", &shape, expected()));
        }
        let all = read_floats(d).map_err(|e| match e {
            FloatRead::Dtype => self.dtype_err(key, "", d.dtype(), "float32 (or float16 / float64)"),
            FloatRead::Decode(m) => self.read_err(key, m),
        })?;
        if all.len() != n * cols {
            return Err(self.read_err(key, format!("{} values for shape {shape:?}", all.len())));
        }
        let mut out = Vec::with_capacity(n * width);
        for r in 0..n {
            out.extend_from_slice(&all[r * cols..r * cols + width]);
        }
        Ok((n, out))
    }
}

enum FloatRead {
    Dtype,
    Decode(String),
}

/// All values of a float dataset as f32 (float16 widened, float64 narrowed, as numpy's `astype(float32)`).
fn read_floats(d: &Dataset) -> std::result::Result<Vec<f32>, FloatRead> {
    let n = d.num_elements().map_err(|e| FloatRead::Decode(e.to_string()))? as usize;
    let decode = |e: hdf5_reader::error::Error| FloatRead::Decode(e.to_string());
    match d.dtype() {
        Datatype::FloatingPoint { size: 4, .. } => {
            let mut out = vec![0f32; n];
            d.read_into(&mut out).map_err(decode)?;
            Ok(out)
        }
        Datatype::FloatingPoint { size: 8, .. } => {
            let mut out = vec![0f64; n];
            d.read_into(&mut out).map_err(decode)?;
            Ok(out.into_iter().map(|v| v as f32).collect())
        }
        Datatype::FloatingPoint { size: 2, byte_order } => {
            let big = matches!(byte_order, hdf5_reader::ByteOrder::BigEndian);
            let raw = d.read_raw_bytes().map_err(decode)?;
            if raw.len() != 2 * n {
                return Err(FloatRead::Decode(format!("{} bytes for {n} float16 values", raw.len())));
            }
            Ok(raw
                .chunks_exact(2)
                .map(|b| {
                    f16_to_f32(if big { u16::from_be_bytes([b[0], b[1]]) } else { u16::from_le_bytes([b[0], b[1]]) })
                })
                .collect())
        }
        _ => Err(FloatRead::Dtype),
    }
}

/// IEEE binary16 → binary32 (exact: every half is a float).
fn f16_to_f32(h: u16) -> f32 {
    let sign = u32::from(h >> 15) << 31;
    let exp = u32::from((h >> 10) & 0x1f);
    let frac = u32::from(h & 0x3ff);
    let bits = match (exp, frac) {
        (0, 0) => sign,
        // Subnormal half: value = frac · 2^-24, a normal float.
        (0, _) => return f32::from_bits(sign) + (frac as f32) * 2f32.powi(-24) * if sign != 0 { -1.0 } else { 1.0 },
        (0x1f, _) => sign | 0x7f80_0000 | (frac << 13),
        _ => sign | ((exp + 127 - 15) << 23) | (frac << 13),
    };
    f32::from_bits(bits)
}

fn is_not_found(e: &hdf5_reader::error::Error) -> bool {
    use hdf5_reader::error::Error as E;
    match e {
        E::DatasetNotFound(_) | E::GroupNotFound(_) => true,
        E::Context { source, .. } => is_not_found(source),
        _ => false,
    }
}

/// DUET's feature files as a [`FeatureSource`]; decoded viewpoints are cached.
#[derive(Debug)]
pub struct Hdf5Features {
    views: File,
    objects: Option<File>,
    config: Hdf5FeatureConfig,
    cache: Cache,
}

impl Hdf5Features {
    /// Open the files (superblocks only; datasets are read on demand).
    pub fn open(config: Hdf5FeatureConfig) -> std::result::Result<Self, Hdf5FeatureError> {
        if config.image_feat_size == 0 {
            return Err(Hdf5FeatureError::Config("image_feat_size must be > 0".into()));
        }
        if config.objects.is_some() && config.obj_feat_size != config.image_feat_size {
            return Err(Hdf5FeatureError::Config(format!(
                "obj_feat_size {} != image_feat_size {}: the loop serves objects at the view width",
                config.obj_feat_size, config.image_feat_size
            )));
        }
        let views = File::open(&config.views)?;
        let objects = config.objects.as_deref().map(File::open).transpose()?;
        Ok(Self { views, objects, config, cache: Cache::default() })
    }

    fn read(&self, scan: &str, viewpoint: &str) -> std::result::Result<ViewpointFeatures, Hdf5FeatureError> {
        let key = format!("{scan}_{viewpoint}");
        let dim = self.config.image_feat_size;
        let Some(d) = self.views.dataset(&key)? else {
            return Err(Hdf5FeatureError::MissingKey {
                path: self.views.path.clone(),
                scan: scan.into(),
                viewpoint: viewpoint.into(),
            });
        };
        let (_, views) = self.views.matrix(&key, &d, Some(sali_env::NUM_VIEWS), dim)?;
        let objects = match &self.objects {
            Some(file) => read_objects(file, &key, self.config.obj_feat_size, self.config.max_objects)?,
            None => Vec::new(),
        };
        Ok(ViewpointFeatures { dim, views, objects })
    }
}

/// `ObjectFeatureDB.load_feature`: rows and the `obj_ids` / `directions` / `sizes` attributes; no key = none.
fn read_objects(
    file: &File,
    key: &str,
    width: usize,
    max_objects: Option<usize>,
) -> std::result::Result<Vec<ObjectFeature>, Hdf5FeatureError> {
    let Some(d) = file.dataset(key)? else { return Ok(Vec::new()) };
    let (n, rows) = file.matrix(key, &d, None, width)?;
    let attr = |name: &str| d.attribute(name).map_err(|e| file.read_err(key, format!("attribute {name}: {e}")));
    let ids_attr = attr("obj_ids")?;
    let ids = ids_attr
        .read_strings()
        .map_err(|_| file.dtype_err(key, " attribute obj_ids", &ids_attr.datatype, "strings (h5py.string_dtype())"))?;
    if ids.len() != n {
        return Err(file.shape_err(key, " attribute obj_ids", &ids_attr.shape, format!("[{n}]")));
    }
    let pairs = |name: &str| -> std::result::Result<Vec<[f32; 2]>, Hdf5FeatureError> {
        let a = attr(name)?;
        let what = format!(" attribute {name}");
        if a.shape != [n as u64, 2] {
            return Err(file.shape_err(key, &what, &a.shape, format!("[{n}, 2]")));
        }
        let v: Vec<f32> = a.read_1d::<f32>().map_err(|_| file.dtype_err(key, &what, &a.datatype, "float32"))?;
        Ok(v.chunks_exact(2).map(|p| [p[0], p[1]]).collect())
    };
    let (directions, sizes) = (pairs("directions")?, pairs("sizes")?);
    let keep = max_objects.unwrap_or(n).min(n);
    Ok((0..keep)
        .map(|k| ObjectFeature {
            obj_id: ids[k].clone(),
            feature: rows[k * width..(k + 1) * width].to_vec(),
            heading: f64::from(directions[k][0]),
            elevation: f64::from(directions[k][1]),
            box_fts: box_fts(sizes[k][0], sizes[k][1]),
        })
        .collect())
}

impl FeatureSource for Hdf5Features {
    fn dim(&self) -> usize {
        self.config.image_feat_size
    }

    fn features(&self, scan: &str, viewpoint: &str) -> Result<Arc<ViewpointFeatures>> {
        self.cache.get_or(scan, viewpoint, || Ok(self.read(scan, viewpoint)?))
    }
}

#[cfg(test)]
mod tests {
    use super::f16_to_f32;

    #[test]
    fn halves_widen_exactly() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24));
        assert_eq!(f16_to_f32(0x8001), -(2f32.powi(-24)));
        assert_eq!(f16_to_f32(0x7c00), f32::INFINITY);
        assert!(f16_to_f32(0x7e00).is_nan());
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
    }
}
