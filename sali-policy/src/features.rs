//! Precomputed view and object features of a world, one safetensors file per world, read memory-mapped (our
//! counterpart of DUET's HDF5 feature files: `pano_*.hdf5` rows of 36 views, REVERIE's object features).
//!
//! Layout (every tensor little-endian, row-major):
//!
//! | tensor | dtype, shape | what |
//! |---|---|---|
//! | `view_features` | F32 `[N, 36, D]` | the 36 views of viewpoint row `r`, index `12·e + h` |
//! | `view_semantics` | F32 `[N, 36, C]` | optional: each view's mpcat40 histogram (the MRC target) |
//! | `object_offsets` | I64 `[N + 1]` | objects of row `r` are `object_offsets[r]..object_offsets[r+1]` |
//! | `object_features` | F32 `[M, D]` | the encoder on each object's box crop |
//! | `object_directions` | F32 `[M, 2]` | heading, elevation of the box centre, radians, world frame |
//! | `object_sizes` | F32 `[M, 2]` | box width, height in 640 × 480 view pixels (DUET's `sizes`) |
//!
//! `__metadata__`: `format` = `sali-features`, `version` = `1`, `feature_size` = `D`, `viewpoints` = JSON
//! `[[scan, viewpoint], …]` (row order), `object_ids` = JSON `[objId, …]` (as in `BBoxes.json`), plus free
//! provenance keys (encoder config, weights, command). A writer's file appears atomically (temp + rename).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use safetensors::tensor::{Dtype, Metadata, TensorView};

use crate::error::{PolicyError, Result};

/// `format` value of a feature file.
pub const FEATURE_FORMAT: &str = "sali-features";
/// `version` value this crate writes and reads.
pub const FEATURE_VERSION: &str = "1";
/// Discrete views per viewpoint.
pub const VIEWS_PER_VIEWPOINT: usize = 36;
/// DUET's object box features divide by the Matterport frame size.
const FRAME: [f32; 2] = [640.0, 480.0];

/// The objects visible from one viewpoint (DUET's `obj_img_fts` and the attributes of its `obj_loc_fts`).
#[derive(Debug, Clone)]
pub struct ObjectFeatures {
    /// `[n, D]` (`n` may be 0).
    pub features: Tensor,
    /// Object ids (`objId`, as `BBoxes.json` keys them), one per row.
    pub ids: Vec<String>,
    /// Heading and elevation of each box centre, radians, world frame (heading from +y turning right).
    pub directions: Vec<[f32; 2]>,
    /// Box width and height in 640 × 480 view pixels.
    pub sizes: Vec<[f32; 2]>,
}

impl ObjectFeatures {
    /// Number of objects.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether no object is visible.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// DUET's object `loc_fts [n, 7]` seen from `(base_heading, base_elevation)`: `[sin h, cos h, sin e, cos e,
    /// h/480, w/640, (h/480)(w/640)]` with `h, e` the box direction minus the base (`get_object_feature`).
    pub fn loc_fts(&self, base_heading: f32, base_elevation: f32, device: &Device) -> Result<Tensor> {
        let mut data = Vec::with_capacity(7 * self.len());
        for ([heading, elevation], [w, h]) in self.directions.iter().zip(&self.sizes) {
            let (dh, de) = (heading - base_heading, elevation - base_elevation);
            let (bh, bw) = (h / FRAME[1], w / FRAME[0]);
            data.extend_from_slice(&[dh.sin(), dh.cos(), de.sin(), de.cos(), bh, bw, bh * bw]);
        }
        Ok(Tensor::from_vec(data, (self.len(), 7), device)?)
    }
}

/// One object to write.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectRecord {
    /// `objId`.
    pub id: String,
    /// `D` values.
    pub feature: Vec<f32>,
    /// Heading, elevation of the box centre, radians.
    pub direction: [f32; 2],
    /// Box width, height in 640 × 480 pixels.
    pub size: [f32; 2],
}

/// Collects the rows of a feature file, then writes it atomically.
#[derive(Debug, Clone)]
pub struct FeatureWriter {
    feature_size: usize,
    semantic_classes: usize,
    viewpoints: Vec<(String, String)>,
    seen: HashMap<(String, String), usize>,
    views: Vec<f32>,
    semantics: Vec<f32>,
    offsets: Vec<i64>,
    object_features: Vec<f32>,
    object_ids: Vec<String>,
    object_directions: Vec<f32>,
    object_sizes: Vec<f32>,
    metadata: BTreeMap<String, String>,
}

impl FeatureWriter {
    /// A writer of `D = feature_size` features and `C = semantic_classes` histogram classes (0: no histograms).
    pub fn new(feature_size: usize, semantic_classes: usize) -> Self {
        Self {
            feature_size,
            semantic_classes,
            viewpoints: Vec::new(),
            seen: HashMap::new(),
            views: Vec::new(),
            semantics: Vec::new(),
            offsets: vec![0],
            object_features: Vec::new(),
            object_ids: Vec::new(),
            object_directions: Vec::new(),
            object_sizes: Vec::new(),
            metadata: BTreeMap::new(),
        }
    }

    /// A provenance entry of `__metadata__` (the reserved keys of the layout are refused).
    pub fn set_metadata(&mut self, key: &str, value: impl Into<String>) -> Result<()> {
        if ["format", "version", "feature_size", "viewpoints", "object_ids"].contains(&key) {
            return Err(crate::error::input_err("metadata", format!("key {key:?} is reserved")));
        }
        self.metadata.insert(key.to_owned(), value.into());
        Ok(())
    }

    /// Add one viewpoint: `36 · D` view features, `36 · C` histogram values, and its objects.
    pub fn push(
        &mut self,
        scan: &str,
        viewpoint: &str,
        view_features: &[f32],
        view_semantics: &[f32],
        objects: &[ObjectRecord],
    ) -> Result<()> {
        let bad = |name: &str, m: String| crate::error::input_err(name, format!("{scan}/{viewpoint}: {m}"));
        let key = (scan.to_owned(), viewpoint.to_owned());
        if self.seen.contains_key(&key) {
            return Err(bad("viewpoint", "written twice".into()));
        }
        let d = self.feature_size;
        if view_features.len() != VIEWS_PER_VIEWPOINT * d {
            return Err(bad("view features", format!("{} values, expected 36 x {d}", view_features.len())));
        }
        if view_semantics.len() != VIEWS_PER_VIEWPOINT * self.semantic_classes {
            let c = self.semantic_classes;
            return Err(bad("view semantics", format!("{} values, expected 36 x {c}", view_semantics.len())));
        }
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if !finite(view_features) || !finite(view_semantics) {
            return Err(bad("view features", "not finite".into()));
        }
        for o in objects {
            if o.feature.len() != d || !finite(&o.feature) || !finite(&o.direction) || !finite(&o.size) {
                return Err(bad("object", format!("{}: {} values or not finite, expected {d}", o.id, o.feature.len())));
            }
        }
        self.seen.insert(key.clone(), self.viewpoints.len());
        self.viewpoints.push(key);
        self.views.extend_from_slice(view_features);
        self.semantics.extend_from_slice(view_semantics);
        for o in objects {
            self.object_features.extend_from_slice(&o.feature);
            self.object_ids.push(o.id.clone());
            self.object_directions.extend_from_slice(&o.direction);
            self.object_sizes.extend_from_slice(&o.size);
        }
        self.offsets.push(self.object_ids.len() as i64);
        Ok(())
    }

    /// Viewpoints written so far.
    pub fn len(&self) -> usize {
        self.viewpoints.len()
    }

    /// Whether nothing was pushed.
    pub fn is_empty(&self) -> bool {
        self.viewpoints.is_empty()
    }

    /// Write the file atomically: a temporary sibling, synced, then renamed over `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        let (n, m, d, c) = (self.viewpoints.len(), self.object_ids.len(), self.feature_size, self.semantic_classes);
        let f32_bytes = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        let offsets: Vec<u8> = self.offsets.iter().flat_map(|x| x.to_le_bytes()).collect();
        let mut buffers: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = vec![
            ("view_features", Dtype::F32, vec![n, VIEWS_PER_VIEWPOINT, d], f32_bytes(&self.views)),
            ("object_offsets", Dtype::I64, vec![n + 1], offsets),
            ("object_features", Dtype::F32, vec![m, d], f32_bytes(&self.object_features)),
            ("object_directions", Dtype::F32, vec![m, 2], f32_bytes(&self.object_directions)),
            ("object_sizes", Dtype::F32, vec![m, 2], f32_bytes(&self.object_sizes)),
        ];
        if c > 0 {
            buffers.push(("view_semantics", Dtype::F32, vec![n, VIEWS_PER_VIEWPOINT, c], f32_bytes(&self.semantics)));
        }
        let st_err = |e: safetensors::SafeTensorError| PolicyError::Safetensors {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let views = buffers
            .iter()
            .map(|(name, dtype, shape, bytes)| {
                Ok((*name, TensorView::new(*dtype, shape.clone(), bytes).map_err(st_err)?))
            })
            .collect::<Result<Vec<_>>>()?;
        let mut meta: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        meta.insert("format".into(), FEATURE_FORMAT.into());
        meta.insert("version".into(), FEATURE_VERSION.into());
        meta.insert("feature_size".into(), d.to_string());
        let rows: Vec<[&str; 2]> = self.viewpoints.iter().map(|(s, v)| [s.as_str(), v.as_str()]).collect();
        let json_err = |e: serde_json::Error| crate::error::input_err("feature index", e.to_string());
        meta.insert("viewpoints".into(), serde_json::to_string(&rows).map_err(json_err)?);
        meta.insert("object_ids".into(), serde_json::to_string(&self.object_ids).map_err(json_err)?);
        let bytes = safetensors::serialize(views, Some(meta)).map_err(st_err)?;
        write_atomically(path, &bytes)
    }
}

/// Write `bytes` atomically (see [`crate::write_atomically`]), creating the directory.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |source| PolicyError::Io { path: path.to_path_buf(), source };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    sali_io::write_atomically(path, |w| w.write_all(bytes)).map_err(io)
}

/// Byte range of one tensor inside the mapped file, with its shape.
#[derive(Debug, Clone)]
struct Slot {
    start: usize,
    shape: Vec<usize>,
}

/// A feature file, memory-mapped: the index and the small per-object attributes are read at open, features
/// are copied out of the map one viewpoint at a time.
pub struct FeatureFile {
    path: PathBuf,
    map: memmap2::Mmap,
    feature_size: usize,
    rows: HashMap<(String, String), usize>,
    viewpoints: Vec<(String, String)>,
    views: Slot,
    semantics: Option<Slot>,
    offsets: Vec<usize>,
    objects: Slot,
    object_ids: Vec<String>,
    object_directions: Vec<[f32; 2]>,
    object_sizes: Vec<[f32; 2]>,
    metadata: BTreeMap<String, String>,
}

impl std::fmt::Debug for FeatureFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FeatureFile")
            .field("path", &self.path)
            .field("viewpoints", &self.viewpoints.len())
            .field("objects", &self.object_ids.len())
            .field("feature_size", &self.feature_size)
            .finish()
    }
}

impl FeatureFile {
    /// Map and validate a feature file: the safetensors header (its claimed length is checked against the
    /// file's before anything is read), the format tag, and every tensor's dtype and shape against the index.
    pub fn open(path: &Path) -> Result<Self> {
        let io = |source| PolicyError::Io { path: path.to_path_buf(), source };
        let bad = |message: String| PolicyError::FeatureFile { path: path.to_path_buf(), message };
        let file = std::fs::File::open(path).map_err(io)?;
        // SAFETY: mapped read-only. Like every mmap user we rely on nobody truncating the file while it is
        // open; writers of feature files replace them by rename, which leaves this mapping intact.
        #[allow(unsafe_code)]
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        // Bounds the header by the mapped length and checks that the tensors tile the data exactly.
        let (header_len, meta) = safetensors::SafeTensors::read_metadata(&map)
            .map_err(|e| PolicyError::Safetensors { path: path.to_path_buf(), message: e.to_string() })?;
        let data_start = 8 + header_len;
        let metadata: BTreeMap<String, String> = meta.metadata().clone().unwrap_or_default().into_iter().collect();
        let get = |key: &str| metadata.get(key).ok_or_else(|| bad(format!("metadata has no `{key}`")));
        if get("format")? != FEATURE_FORMAT {
            return Err(bad(format!("format {:?}, expected {FEATURE_FORMAT:?}", get("format")?)));
        }
        if get("version")? != FEATURE_VERSION {
            return Err(bad(format!("version {:?}, this reader reads {FEATURE_VERSION}", get("version")?)));
        }
        let feature_size: usize =
            get("feature_size")?.parse().map_err(|_| bad(format!("feature_size {:?}", get("feature_size"))))?;
        let viewpoints: Vec<(String, String)> = serde_json::from_str::<Vec<[String; 2]>>(get("viewpoints")?)
            .map_err(|e| bad(format!("viewpoints: {e}")))?
            .into_iter()
            .map(|[s, v]| (s, v))
            .collect();
        let object_ids: Vec<String> =
            serde_json::from_str(get("object_ids")?).map_err(|e| bad(format!("object_ids: {e}")))?;
        let (n, m, d) = (viewpoints.len(), object_ids.len(), feature_size);
        let slot = |name: &str, dtype: Dtype, shape: &[Option<usize>]| -> Result<Slot> {
            slot_of(&meta, data_start, name, dtype, shape).map_err(bad)
        };
        let views = slot("view_features", Dtype::F32, &[Some(n), Some(VIEWS_PER_VIEWPOINT), None])?;
        if views.shape[2] != d {
            return Err(PolicyError::FeatureSize { path: path.to_path_buf(), expected: d, found: views.shape[2] });
        }
        let semantics = match meta.info("view_semantics") {
            None => None,
            Some(_) => Some(slot("view_semantics", Dtype::F32, &[Some(n), Some(VIEWS_PER_VIEWPOINT), None])?),
        };
        let offsets_slot = slot("object_offsets", Dtype::I64, &[Some(n + 1)])?;
        let objects = slot("object_features", Dtype::F32, &[Some(m), Some(d)])?;
        let dirs = slot("object_directions", Dtype::F32, &[Some(m), Some(2)])?;
        let sizes = slot("object_sizes", Dtype::F32, &[Some(m), Some(2)])?;
        let read_i64 = |s: &Slot, k: usize| -> i64 {
            let at = s.start + 8 * k;
            i64::from_le_bytes(map[at..at + 8].try_into().unwrap_or([0; 8]))
        };
        let read_pairs = |s: &Slot| -> Vec<[f32; 2]> {
            (0..m).map(|k| [f32_at(&map, s.start + 8 * k), f32_at(&map, s.start + 8 * k + 4)]).collect()
        };
        let mut offsets = Vec::with_capacity(n + 1);
        for k in 0..=n {
            let o = read_i64(&offsets_slot, k);
            let prev = offsets.last().copied().unwrap_or(0);
            if o < prev as i64 || o as usize > m || (k == 0 && o != 0) {
                return Err(bad(format!("object_offsets[{k}] = {o} is not in {prev}..={m}")));
            }
            offsets.push(o as usize);
        }
        if offsets.last() != Some(&m) {
            return Err(bad(format!("object_offsets end at {:?}, {m} objects", offsets.last())));
        }
        let mut rows = HashMap::with_capacity(n);
        for (i, key) in viewpoints.iter().enumerate() {
            if rows.insert(key.clone(), i).is_some() {
                return Err(bad(format!("viewpoint {}/{} is listed twice", key.0, key.1)));
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            feature_size,
            rows,
            viewpoints,
            views,
            semantics,
            offsets,
            object_directions: read_pairs(&dirs),
            object_sizes: read_pairs(&sizes),
            objects,
            object_ids,
            metadata,
            map,
        })
    }

    /// `D`.
    pub fn feature_size(&self) -> usize {
        self.feature_size
    }

    /// Fail with [`PolicyError::FeatureSize`] unless the features are `expected` wide (the policy's
    /// `image_feat_size`).
    pub fn ensure_feature_size(&self, expected: usize) -> Result<()> {
        if self.feature_size != expected {
            return Err(PolicyError::FeatureSize { path: self.path.clone(), expected, found: self.feature_size });
        }
        Ok(())
    }

    /// Every (scan, viewpoint), in file order.
    pub fn viewpoints(&self) -> &[(String, String)] {
        &self.viewpoints
    }

    /// Whether the file has a row for this viewpoint.
    pub fn contains(&self, scan: &str, viewpoint: &str) -> bool {
        self.rows.contains_key(&(scan.to_owned(), viewpoint.to_owned()))
    }

    /// The `__metadata__` map (layout keys and provenance).
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    fn row(&self, scan: &str, viewpoint: &str) -> Result<usize> {
        self.rows.get(&(scan.to_owned(), viewpoint.to_owned())).copied().ok_or_else(|| PolicyError::UnknownViewpoint {
            path: self.path.clone(),
            scan: scan.to_owned(),
            viewpoint: viewpoint.to_owned(),
        })
    }

    fn floats(&self, start: usize, count: usize, shape: &[usize]) -> Result<Tensor> {
        let bytes = &self.map[start..start + 4 * count];
        Ok(Tensor::from_raw_buffer(bytes, DType::F32, shape, &Device::Cpu)?)
    }

    /// The 36 view features of a viewpoint, `[36, D]` (CPU, f32).
    pub fn view_features(&self, scan: &str, viewpoint: &str) -> Result<Tensor> {
        let r = self.row(scan, viewpoint)?;
        let per = VIEWS_PER_VIEWPOINT * self.feature_size;
        self.floats(self.views.start + 4 * r * per, per, &[VIEWS_PER_VIEWPOINT, self.feature_size])
    }

    /// The 36 views' semantic histograms `[36, C]`, if the file holds them.
    pub fn view_semantics(&self, scan: &str, viewpoint: &str) -> Result<Option<Tensor>> {
        let r = self.row(scan, viewpoint)?;
        let Some(slot) = &self.semantics else { return Ok(None) };
        let c = slot.shape[2];
        let per = VIEWS_PER_VIEWPOINT * c;
        self.floats(slot.start + 4 * r * per, per, &[VIEWS_PER_VIEWPOINT, c]).map(Some)
    }

    /// The objects visible from a viewpoint (possibly none).
    pub fn object_features(&self, scan: &str, viewpoint: &str) -> Result<ObjectFeatures> {
        let r = self.row(scan, viewpoint)?;
        let (a, b) = (self.offsets[r], self.offsets[r + 1]);
        let d = self.feature_size;
        Ok(ObjectFeatures {
            features: self.floats(self.objects.start + 4 * a * d, (b - a) * d, &[b - a, d])?,
            ids: self.object_ids[a..b].to_vec(),
            directions: self.object_directions[a..b].to_vec(),
            sizes: self.object_sizes[a..b].to_vec(),
        })
    }
}

fn f32_at(map: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(map[at..at + 4].try_into().unwrap_or([0; 4]))
}

/// Where a tensor lies, checked against the dtype and the shape the index implies (`None`: any size).
fn slot_of(
    meta: &Metadata,
    data_start: usize,
    name: &str,
    dtype: Dtype,
    shape: &[Option<usize>],
) -> std::result::Result<Slot, String> {
    let info = meta.info(name).ok_or_else(|| format!("no tensor `{name}`"))?;
    if info.dtype != dtype {
        return Err(format!("`{name}` is {:?}, expected {dtype:?}", info.dtype));
    }
    let fits = info.shape.len() == shape.len() && info.shape.iter().zip(shape).all(|(&a, b)| b.is_none_or(|b| a == b));
    if !fits {
        let want: Vec<String> = shape.iter().map(|s| s.map_or("_".into(), |v| v.to_string())).collect();
        return Err(format!("`{name}` has shape {:?}, expected [{}]", info.shape, want.join(", ")));
    }
    // read_metadata checked that the offsets tile the data and match shape × dtype.
    Ok(Slot { start: data_start + info.data_offsets.0, shape: info.shape.clone() })
}
