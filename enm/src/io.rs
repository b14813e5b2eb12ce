//! Model files: safetensors, loadable by PyTorch code.
//!
//! Tensors (all `F32`, little endian):
//! - `grid.features` `[H, W, D]`: row `iy` (y index), column `ix` (x index);
//!   corner `(ix, iy)` sits at map-frame `origin + res * (ix, iy)`.
//! - `sdf.{k}.weight` `[out, in]`, `sdf.{k}.bias` `[out]` for the hidden layers
//!   `k = 0..sdf_layers` (ReLU), `sdf.head.weight` `[1, in]`,
//!   `sdf.head.bias` `[1]`;
//! - `psdf.{k}.weight`, `psdf.{k}.bias`, `psdf.head.weight`, `psdf.head.bias`
//!   likewise. The PSDF input is the last SDF hidden layer ++ the positional
//!   encoding `[dx, dy, sin(2^k dx), sin(2^k dy), cos(2^k dx), cos(2^k dy)]`
//!   for `k = 0..pe_bands` with `d = (cos a, sin a)`.
//!
//! Metadata (strings): `format = "enm"`, `format_version = "1"`,
//! `grid.origin_x`, `grid.origin_y`, `grid.resolution` (metres, exact f32
//! text), `grid.origin` (`[x, y]`), `grid.shape` (`[H, W, D]`),
//! `grid.layout`, `model_config` (JSON of [`crate::ModelConfig`]),
//! `layer_sizes` (JSON), `pe_bands`, `pe_layout`, `layer_norm_eps`,
//! `unknown_distance`, `train_recipe` (JSON of [`crate::TrainConfig`]),
//! `data_hash` (SHA-256 hex of the training data).

use crate::net::{GridGeom, Linear, Network};
use crate::{Enm, EnmError, ModelConfig, UNKNOWN_DISTANCE};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;
use std::path::Path;

/// Format version written (and the only one read) by this build.
pub const FORMAT_VERSION: u32 = 1;

/// Most SDF (and, separately, PSDF) hidden layers a model file may declare
/// (the paper uses 3); checked before any layer is allocated.
pub const MAX_LAYERS: usize = 64;

fn bytes_of(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn layer_names(net: &Network<f32>) -> Vec<String> {
    let mut names: Vec<String> = (0..net.sdf.len()).map(|k| format!("sdf.{k}")).collect();
    names.push("sdf.head".into());
    names.extend((0..net.psdf.len()).map(|k| format!("psdf.{k}")));
    names.push("psdf.head".into());
    names
}

/// The same safetensors file with its JSON header keys in sorted order, so
/// that a model's file is the same bytes in every run (the serializer
/// writes the metadata in hash-map order, which changes from run to run).
/// The header keeps its length (the same keys and values, reordered; padded
/// with spaces as the format allows), so the tensor offsets stay valid. Any
/// unexpected layout is returned unchanged.
fn canonical_header(mut bytes: Vec<u8>) -> Vec<u8> {
    let Some(len) = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().unwrap()))
    else {
        return bytes;
    };
    let Some(end) = usize::try_from(len).ok().and_then(|n| n.checked_add(8)) else {
        return bytes;
    };
    let Some(header) = bytes.get(8..end) else {
        return bytes;
    };
    // serde_json's map is a BTreeMap: keys come out sorted.
    let Ok(v) = serde_json::from_slice::<serde_json::Value>(header) else {
        return bytes;
    };
    let Ok(sorted) = serde_json::to_vec(&v) else {
        return bytes;
    };
    if sorted.len() > header.len() {
        return bytes;
    }
    let pad = header.len() - sorted.len();
    bytes[8..end - pad].copy_from_slice(&sorted);
    bytes[end - pad..end].fill(b' ');
    bytes
}

/// How model files are named in a temporary file and when a directory is
/// given instead of a file.
const MODEL_FILE: fsutil::OutputNaming = fsutil::OutputNaming {
    fallback_name: "model",
    directory_refusal: "the path is a directory; give a file name such as map.enm.safetensors",
};

impl Enm {
    /// Writes the model to `path` (safetensors) by the rules of
    /// [`fsutil`]: a temporary file next to it (next to a symbolic
    /// link's target), synced, then renamed, so a crash never leaves a
    /// truncated model; devices are written directly; directories and
    /// read-only files are refused.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), EnmError> {
        let path = path.as_ref();
        let bytes = self.serialize(path)?;
        fsutil::write_bytes(path, &bytes, &MODEL_FILE).map_err(|source| EnmError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// The bytes [`Enm::save`] writes (safetensors), for callers that put
    /// the file in place themselves.
    pub fn to_bytes(&self) -> Result<Vec<u8>, EnmError> {
        self.serialize(Path::new("<model in memory>"))
    }

    /// Serializes the model; `path` only names it in error messages.
    fn serialize(&self, path: &Path) -> Result<Vec<u8>, EnmError> {
        let net = &self.net;
        let g = &net.geom;
        let mut meta = HashMap::new();
        let mut put = |k: &str, v: String| {
            meta.insert(k.to_string(), v);
        };
        put("format", "enm".into());
        put("format_version", FORMAT_VERSION.to_string());
        put("grid.origin_x", g.origin[0].to_string());
        put("grid.origin_y", g.origin[1].to_string());
        put("grid.resolution", g.res.to_string());
        put("grid.origin", format!("[{}, {}]", g.origin[0], g.origin[1]));
        put(
            "grid.shape",
            format!("[{}, {}, {}]", g.ny, g.nx, net.shape.feature_dim),
        );
        put(
            "grid.layout",
            "[H, W, D] row-major; row = y index, column = x index; corner (ix, iy) at \
             origin + resolution * (ix, iy), metres, map frame; bilinear interpolation"
                .into(),
        );
        put(
            "model_config",
            serde_json::to_string(&self.config).unwrap_or_default(),
        );
        let sizes = |ls: &[Linear<f32>], head: &Linear<f32>| -> Vec<[usize; 2]> {
            ls.iter()
                .chain(std::iter::once(head))
                .map(|l| [l.n_in, l.n_out])
                .collect()
        };
        put(
            "layer_sizes",
            serde_json::json!({
                "sdf": sizes(&net.sdf, &net.sdf_head),
                "psdf": sizes(&net.psdf, &net.psdf_head),
            })
            .to_string(),
        );
        put("pe_bands", net.shape.pe_bands.to_string());
        put(
            "pe_layout",
            "[dx, dy] then for k in 0..pe_bands: [sin(2^k dx), sin(2^k dy), cos(2^k dx), \
             cos(2^k dy)], d = (cos a, sin a)"
                .into(),
        );
        put("layer_norm_eps", net.ln_eps.to_string());
        put("unknown_distance", UNKNOWN_DISTANCE.to_string());
        put("train_recipe", self.recipe_json.clone());
        put("data_hash", self.data_hash.clone());

        let mut owned: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        owned.push((
            "grid.features".into(),
            vec![g.ny, g.nx, net.shape.feature_dim],
            bytes_of(&net.features),
        ));
        for (name, l) in layer_names(net).into_iter().zip(net.layers()) {
            owned.push((
                format!("{name}.weight"),
                vec![l.n_out, l.n_in],
                bytes_of(&l.w),
            ));
            owned.push((format!("{name}.bias"), vec![l.n_out], bytes_of(&l.b)));
        }
        let mut views = Vec::new();
        for (name, shape, data) in &owned {
            let v = TensorView::new(Dtype::F32, shape.clone(), data).map_err(|e| EnmError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::other(e.to_string()),
            })?;
            views.push((name.clone(), v));
        }
        let bytes = safetensors::serialize(views, Some(meta)).map_err(|e| EnmError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(e.to_string()),
        })?;
        Ok(canonical_header(bytes))
    }

    /// Reads a model written by [`Enm::save`]. Never panics on bad files: a
    /// file that is not safetensors, another format version, missing
    /// metadata, a missing tensor, a wrong shape, a non-finite value in any
    /// tensor, or metadata that contradicts the tensors or the model
    /// configuration (`grid.shape`, `grid.origin`, `grid.resolution`,
    /// `layer_sizes`, `pe_bands`, `layer_norm_eps`, `unknown_distance`, and a
    /// grid that does not match `model_config.bounds`) give a clear error
    /// naming the file and the tensor or key.
    pub fn load(path: impl AsRef<Path>) -> Result<Enm, EnmError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| EnmError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }

    /// Parses model bytes; `path` is only used in error messages.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Enm, EnmError> {
        let not_st = |e: safetensors::SafeTensorError| EnmError::NotSafetensors {
            path: path.to_path_buf(),
            reason: format!("{e:?}"),
        };
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(not_st)?;
        let st = SafeTensors::deserialize(bytes).map_err(not_st)?;
        let empty = HashMap::new();
        let meta = Meta {
            map: header.metadata().as_ref().unwrap_or(&empty),
            path,
        };
        meta.check_format()?;
        let config = meta.model_config()?;
        let grid = meta.grid_placement(&config)?;
        let shape = config.shape();
        let fs = meta.feature_grid_shape(&st, &config, &grid)?;
        let geom = GridGeom::new([grid.ox, grid.oy], grid.res, fs[1], fs[0]);
        let mut net = Network::<f32>::zeros(shape, geom, grid.ln_eps as f64);
        meta.check_layer_sizes(&net)?;
        let read = |name: &str, expected: &[usize]| read_tensor(&st, path, name, expected);
        net.features = read("grid.features", &[fs[0], fs[1], shape.feature_dim])?;
        let names = layer_names(&net);
        for (name, layer) in names.into_iter().zip(net.layers_mut()) {
            layer.w = read(&format!("{name}.weight"), &[layer.n_out, layer.n_in])?;
            layer.b = read(&format!("{name}.bias"), &[layer.n_out])?;
        }
        let recipe = meta.map.get("train_recipe").cloned().unwrap_or_default();
        let hash = meta.map.get("data_hash").cloned().unwrap_or_default();
        let mut config = config;
        config.grid_res = grid.res;
        Ok(Enm::from_network(config, net, recipe, hash))
    }
}

/// The metadata of a model file, with its path for error messages.
struct Meta<'a> {
    map: &'a HashMap<String, String>,
    path: &'a Path,
}

/// Grid placement and layer-norm epsilon read from the metadata.
struct GridPlacement {
    /// Map-frame origin of corner (0, 0), metres.
    ox: f32,
    oy: f32,
    /// Cell size, metres.
    res: f32,
    ln_eps: f32,
}

/// `a` and `b` agree to about 1e-6 (relative, absolute near 0).
fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-6 * (1.0 + a.abs().max(b.abs()))
}

impl Meta<'_> {
    fn p(&self) -> std::path::PathBuf {
        self.path.to_path_buf()
    }

    /// A [`EnmError::BadMetadata`] for `key`.
    fn bad(&self, key: &str, reason: String) -> EnmError {
        EnmError::BadMetadata {
            path: self.p(),
            key: key.into(),
            reason,
        }
    }

    fn get(&self, key: &str) -> Result<&String, EnmError> {
        self.map
            .get(key)
            .ok_or_else(|| self.bad(key, "is missing".into()))
    }

    fn num(&self, key: &str) -> Result<f32, EnmError> {
        let s = self.get(key)?;
        s.parse::<f32>()
            .map_err(|_| self.bad(key, format!("is not a number: {s:?}")))
    }

    /// `format = "enm"` and `format_version` = [`FORMAT_VERSION`].
    fn check_format(&self) -> Result<(), EnmError> {
        let version = self.map.get("format_version").cloned();
        if self.map.get("format").map(String::as_str) != Some("enm")
            || version.as_deref() != Some(&FORMAT_VERSION.to_string())
        {
            return Err(EnmError::FormatVersion {
                path: self.p(),
                found: version,
                supported: FORMAT_VERSION,
            });
        }
        Ok(())
    }

    /// `model_config`: valid JSON, a valid configuration, at most
    /// [`MAX_LAYERS`] hidden layers per MLP.
    fn model_config(&self) -> Result<ModelConfig, EnmError> {
        let config: ModelConfig = serde_json::from_str(self.get("model_config")?)
            .map_err(|e| self.bad("model_config", format!("is not valid JSON: {e}")))?;
        config
            .validate()
            .map_err(|e| self.bad("model_config", e.to_string()))?;
        if config.sdf_layers > MAX_LAYERS || config.psdf_layers > MAX_LAYERS {
            return Err(self.bad(
                "model_config",
                format!(
                    "has {} SDF and {} PSDF hidden layers; a model file may have at most \
                     {MAX_LAYERS} of each (enm::io::MAX_LAYERS)",
                    config.sdf_layers, config.psdf_layers
                ),
            ));
        }
        Ok(config)
    }

    /// Grid origin and resolution, layer-norm epsilon, and the optional
    /// keys that must agree with them and with `config` (`grid.origin`,
    /// `pe_bands`, `unknown_distance`).
    fn grid_placement(&self, config: &ModelConfig) -> Result<GridPlacement, EnmError> {
        let ox = self.num("grid.origin_x")?;
        let oy = self.num("grid.origin_y")?;
        let res = self.num("grid.resolution")?;
        let ln_eps = self.num("layer_norm_eps")?;
        if !(res.is_finite() && res > 0.0 && ox.is_finite() && oy.is_finite()) {
            return Err(self.bad(
                "grid.resolution",
                "grid origin/resolution must be finite, resolution > 0".into(),
            ));
        }
        if !close(config.grid_res, res) {
            return Err(self.bad(
                "grid.resolution",
                format!(
                    "({res} m) contradicts model_config.grid_res ({} m)",
                    config.grid_res
                ),
            ));
        }
        if !(ln_eps.is_finite() && ln_eps > 0.0 && close(ln_eps, config.layer_norm_eps)) {
            return Err(self.bad(
                "layer_norm_eps",
                format!(
                    "({ln_eps}) must be > 0 and equal model_config.layer_norm_eps ({})",
                    config.layer_norm_eps
                ),
            ));
        }
        if let Some(o) = self.map.get("grid.origin") {
            let parsed: Option<[f32; 2]> = serde_json::from_str(o).ok();
            if !parsed.is_some_and(|[x, y]| close(x, ox) && close(y, oy)) {
                return Err(self.bad(
                    "grid.origin",
                    format!("({o}) contradicts grid.origin_x / grid.origin_y ({ox}, {oy})"),
                ));
            }
        }
        let shape = config.shape();
        if let Some(b) = self.map.get("pe_bands")
            && b.parse::<usize>().ok() != Some(shape.pe_bands)
        {
            return Err(self.bad(
                "pe_bands",
                format!(
                    "({b}) contradicts model_config.pe_bands ({})",
                    shape.pe_bands
                ),
            ));
        }
        if let Some(u) = self.map.get("unknown_distance")
            && u.parse::<f32>().ok() != Some(UNKNOWN_DISTANCE)
        {
            return Err(self.bad(
                "unknown_distance",
                format!(
                    "({u} m) differs from the {UNKNOWN_DISTANCE} m this build predicts in unknown \
                     space; the model was written by an incompatible version"
                ),
            ));
        }
        Ok(GridPlacement {
            ox,
            oy,
            res,
            ln_eps,
        })
    }

    /// The corner counts `[H, W]` (rows along y, columns along x) of the
    /// `grid.features` tensor (`[H, W, feature_dim]`), checked against `grid.shape`, a finite far
    /// corner and `model_config.bounds`.
    fn feature_grid_shape(
        &self,
        st: &SafeTensors,
        config: &ModelConfig,
        grid: &GridPlacement,
    ) -> Result<[usize; 2], EnmError> {
        let shape = config.shape();
        let GridPlacement { ox, oy, res, .. } = *grid;
        let feat = st
            .tensor("grid.features")
            .map_err(|_| EnmError::MissingTensor {
                path: self.p(),
                name: "grid.features".into(),
            })?;
        let fs = feat.shape();
        if fs.len() != 3 || fs[2] != shape.feature_dim || fs[0] < 2 || fs[1] < 2 {
            return Err(EnmError::BadTensor {
                path: self.p(),
                name: "grid.features".into(),
                expected: format!("shape [H >= 2, W >= 2, {}]", shape.feature_dim),
                found: format!("shape {fs:?}"),
            });
        }
        if let Some(g) = self.map.get("grid.shape") {
            let parsed: Option<Vec<usize>> = serde_json::from_str(g).ok();
            if parsed.as_deref() != Some(fs) {
                return Err(self.bad(
                    "grid.shape",
                    format!("({g}) contradicts tensor 'grid.features' of shape {fs:?}"),
                ));
            }
        }
        let far = [
            ox as f64 + res as f64 * (fs[1] - 1) as f64,
            oy as f64 + res as f64 * (fs[0] - 1) as f64,
        ];
        if !far
            .iter()
            .all(|v| v.is_finite() && v.abs() < f32::MAX as f64)
        {
            return Err(EnmError::BadTensor {
                path: self.p(),
                name: "grid.features".into(),
                expected: "a grid whose far corner is a finite f32 map position".into(),
                found: format!("shape {fs:?} at resolution {res} m from ({ox}, {oy})"),
            });
        }
        if let Some(b) = config.bounds {
            let want = config.geometry_for(b).map_err(|e| {
                self.bad(
                    "model_config",
                    format!("bounds {b:?} give an unusable grid: {e}"),
                )
            })?;
            let origin_ok = close(want.origin[0], ox) && close(want.origin[1], oy);
            if !(origin_ok && want.nx == fs[1] && want.ny == fs[0]) {
                return Err(EnmError::BadTensor {
                    path: self.p(),
                    name: "grid.features".into(),
                    expected: format!(
                        "{} x {} corners from ({}, {}) for model_config.bounds {b:?} at {} m",
                        want.ny, want.nx, want.origin[0], want.origin[1], want.res
                    ),
                    found: format!("{} x {} corners from ({ox}, {oy})", fs[0], fs[1]),
                });
            }
        }
        Ok([fs[0], fs[1]])
    }

    /// The optional `layer_sizes` must match the network `config` gives.
    fn check_layer_sizes(&self, net: &Network<f32>) -> Result<(), EnmError> {
        if let Some(ls) = self.map.get("layer_sizes") {
            let sizes = |ls: &[Linear<f32>], head: &Linear<f32>| -> Vec<[usize; 2]> {
                ls.iter()
                    .chain(std::iter::once(head))
                    .map(|l| [l.n_in, l.n_out])
                    .collect()
            };
            let want = serde_json::json!({
                "sdf": sizes(&net.sdf, &net.sdf_head),
                "psdf": sizes(&net.psdf, &net.psdf_head),
            });
            let found: Option<serde_json::Value> = serde_json::from_str(ls).ok();
            if found.as_ref() != Some(&want) {
                return Err(self.bad(
                    "layer_sizes",
                    format!("({ls}) contradicts model_config, which gives {want}"),
                ));
            }
        }
        Ok(())
    }
}

/// Tensor `name` of `st`: F32 of shape `expected`, all values finite.
fn read_tensor(
    st: &SafeTensors,
    path: &Path,
    name: &str,
    expected: &[usize],
) -> Result<Vec<f32>, EnmError> {
    let p = || path.to_path_buf();
    let t = st.tensor(name).map_err(|_| EnmError::MissingTensor {
        path: p(),
        name: name.into(),
    })?;
    if t.dtype() != Dtype::F32 || t.shape() != expected {
        return Err(EnmError::BadTensor {
            path: p(),
            name: name.into(),
            expected: format!("F32 {expected:?}"),
            found: format!("{:?} {:?}", t.dtype(), t.shape()),
        });
    }
    let v: Vec<f32> = t
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        let bad = v.iter().filter(|x| !x.is_finite()).count();
        return Err(EnmError::BadTensor {
            path: p(),
            name: name.into(),
            expected: "finite values only (the model is corrupt or training diverged: \
                       re-train it)"
                .into(),
            found: format!(
                "{bad} non-finite value(s) of {}, the first ({}) at element {i}",
                v.len(),
                v[i]
            ),
        });
    }
    Ok(v)
}
