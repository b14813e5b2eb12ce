//! Efficient neural map (ENM): a dense feature grid plus two tiny MLPs that
//! predict a signed distance (SDF) and a direction-aware projective signed
//! distance (PSDF) in the `map` frame. Units: metres and radians.
//!
//! - [`train()`] fits an ENM to posed 2D scans ([`PosedScan`]) with the paper
//!   recipe ([`TrainConfig`]), hand-written forward/backward passes and Adam.
//! - [`Enm::query_batch`] is the batched, SIMD, parallel query kernel;
//!   [`Enm::query_reference`] is the plain scalar reference it matches
//!   (within 1e-5). For the paper's sizes a specialized kernel ([`paper_kernel`])
//!   with compile-time sizes and a direction table for the first PSDF layer
//!   is used; other sizes use the generic lane kernel ([`query`]).
//! - Training with the paper's sizes uses the specialized gradient kernel
//!   [`paper_gradient`] (tested against the generic f64 path, itself checked
//!   against finite differences).
//! - [`PosedScan`] carries an optional sweep-end pose: beams are de-skewed by
//!   interpolating the laser pose over the sweep ([`PosedScan::beam`]).
//! - [`Enm::save`] / [`Enm::load`] use safetensors (tensor names and layout
//!   in [`io`]).
//!
//! Unknown space: a point is *unknown* when it lies outside the grid, or in a
//! cell whose four corners all have exactly zero features (never touched by
//! training). Unknown points predict [`UNKNOWN_DISTANCE`] for both SDF and
//! PSDF. A cell with at least one non-zero corner is known and evaluated
//! normally (its interpolated features are then normalized by the layer norm).

// Numeric kernels index several parallel arrays with one loop variable on
// purpose (explicit, fixed operation order).
#![allow(clippy::needless_range_loop, clippy::too_many_arguments)]

pub mod baked;
pub mod error;
pub mod gradient;
pub mod io;
pub mod lane;
mod lane_math;
pub mod loss;
pub mod net;
pub mod paper_gradient;
pub mod paper_kernel;
pub mod query;
pub mod train;

pub use baked::{BakeConfig, BakeErrors, BakedEnm};
pub use error::EnmError;
pub use loss::LossTerms;
pub use train::{PosedScan, TrainConfig, TrainProgress, TrainReport, train};

use net::{GridGeom, NetShape, Network};
use serde::{Deserialize, Serialize};

/// Value predicted for both SDF and PSDF in unknown space (cells never touched
/// by training, or outside the grid), metres.
pub const UNKNOWN_DISTANCE: f32 = 5.0;

/// Model sizes and grid placement. Defaults are the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ModelConfig {
    /// Grid cell size, metres (paper: 0.1).
    pub grid_res: f32,
    /// Features per grid corner, D (paper: 4).
    pub feature_dim: usize,
    /// Width of the SDF hidden layers (paper: 4).
    pub sdf_width: usize,
    /// Number of SDF hidden layers (paper: 3).
    pub sdf_layers: usize,
    /// Width of the PSDF hidden layers (paper: 22 = 4 + 18).
    pub psdf_width: usize,
    /// Number of PSDF hidden layers (paper: 3).
    pub psdf_layers: usize,
    /// Positional-encoding bands L of the ray direction (paper: 4).
    pub pe_bands: usize,
    /// Layer-norm epsilon (PyTorch default 1e-5; any value > 0 keeps zero
    /// features at a zero output).
    pub layer_norm_eps: f32,
    /// Margin added around the data (scan end points and laser positions)
    /// when the grid bounds come from the data, metres.
    pub grid_margin: f32,
    /// Explicit map-frame grid bounds `[min_x, min_y, max_x, max_y]`, metres;
    /// `None` derives them from the data.
    pub bounds: Option<[f32; 4]>,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            grid_res: 0.1,
            feature_dim: 4,
            sdf_width: 4,
            sdf_layers: 3,
            psdf_width: 22,
            psdf_layers: 3,
            pe_bands: 4,
            layer_norm_eps: 1e-5,
            grid_margin: 1.0,
            bounds: None,
        }
    }
}

/// Largest grid accepted (corners), to turn absurd bounds into an error.
pub const MAX_GRID_CORNERS: usize = 200_000_000;

impl ModelConfig {
    /// Checks the sizes; tells the user which field is wrong.
    pub fn validate(&self) -> Result<(), EnmError> {
        let bad = |m: String| Err(EnmError::InvalidConfig(m));
        if !(self.grid_res.is_finite() && self.grid_res > 0.0) {
            return bad(format!("grid_res must be > 0 m, got {}", self.grid_res));
        }
        let shape = self.shape();
        if self.feature_dim == 0 || self.feature_dim > net::MAX_WIDTH {
            return bad(format!(
                "feature_dim must be in 1..={}, got {}",
                net::MAX_WIDTH,
                self.feature_dim
            ));
        }
        if self.sdf_width == 0 || self.sdf_width > net::MAX_WIDTH {
            return bad(format!(
                "sdf_width must be in 1..={}, got {}",
                net::MAX_WIDTH,
                self.sdf_width
            ));
        }
        if self.sdf_layers == 0 && self.sdf_width != self.feature_dim {
            return bad("with sdf_layers = 0, sdf_width must equal feature_dim".into());
        }
        if self.psdf_width == 0 || self.psdf_width > net::MAX_WIDTH {
            return bad(format!(
                "psdf_width must be in 1..={}, got {}",
                net::MAX_WIDTH,
                self.psdf_width
            ));
        }
        if shape.psdf_in() > net::MAX_WIDTH {
            return bad(format!(
                "PSDF input (sdf_width + 2 + 4 pe_bands = {}) must be <= {}",
                shape.psdf_in(),
                net::MAX_WIDTH
            ));
        }
        if !(self.layer_norm_eps.is_finite() && self.layer_norm_eps > 0.0) {
            return bad(format!(
                "layer_norm_eps must be > 0, got {}",
                self.layer_norm_eps
            ));
        }
        if !(self.grid_margin.is_finite() && self.grid_margin >= 0.0) {
            return bad(format!(
                "grid_margin must be >= 0 m, got {}",
                self.grid_margin
            ));
        }
        if let Some(b) = self.bounds
            && !(b.iter().all(|v| v.is_finite()) && b[2] > b[0] && b[3] > b[1])
        {
            return bad(format!(
                "bounds must be finite [min_x, min_y, max_x, max_y] with max > min, got {b:?}"
            ));
        }
        Ok(())
    }

    /// Network sizes.
    pub fn shape(&self) -> NetShape {
        NetShape {
            feature_dim: self.feature_dim,
            sdf_width: if self.sdf_layers == 0 {
                self.feature_dim
            } else {
                self.sdf_width
            },
            sdf_layers: self.sdf_layers,
            psdf_width: self.psdf_width,
            psdf_layers: self.psdf_layers,
            pe_bands: self.pe_bands,
        }
    }

    /// Grid geometry covering `[min_x, min_y, max_x, max_y]` (metres); the
    /// origin is snapped down to a multiple of the resolution.
    pub fn geometry_for(&self, b: [f32; 4]) -> Result<GridGeom, EnmError> {
        let r = self.grid_res as f64;
        let ox = (b[0] as f64 / r).floor() * r;
        let oy = (b[1] as f64 / r).floor() * r;
        let nx = ((b[2] as f64 - ox) / r).ceil() as usize + 1;
        let ny = ((b[3] as f64 - oy) / r).ceil() as usize + 1;
        let nx = nx.max(2);
        let ny = ny.max(2);
        if nx.saturating_mul(ny) > MAX_GRID_CORNERS {
            return Err(EnmError::GridTooLarge {
                nx,
                ny,
                max: MAX_GRID_CORNERS,
            });
        }
        Ok(GridGeom::new([ox as f32, oy as f32], self.grid_res, nx, ny))
    }
}

/// A trained (or loaded) ENM.
#[derive(Clone, Debug)]
pub struct Enm {
    pub(crate) config: ModelConfig,
    pub(crate) net: Network<f32>,
    pub(crate) known: Vec<bool>,
    /// Specialized kernel data for the paper sizes (`None` otherwise).
    pub(crate) paper: Option<std::sync::Arc<paper_kernel::PaperNet>>,
    pub(crate) recipe_json: String,
    pub(crate) data_hash: String,
}

impl Enm {
    /// Wraps a network (e.g. built by hand or by a test). `recipe_json` and
    /// `data_hash` are stored in saved files.
    pub fn from_network(
        config: ModelConfig,
        net: Network<f32>,
        recipe_json: String,
        data_hash: String,
    ) -> Self {
        let known = query::known_cells(&net);
        let paper = paper_kernel::PaperNet::new(&net).map(std::sync::Arc::new);
        Enm {
            config,
            net,
            known,
            paper,
            recipe_json,
            data_hash,
        }
    }

    /// The parameters.
    pub fn network(&self) -> &Network<f32> {
        &self.net
    }

    /// Model configuration (sizes, grid resolution).
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Training recipe as JSON (empty when unknown).
    pub fn recipe_json(&self) -> &str {
        &self.recipe_json
    }

    /// Hash (SHA-256, hex) of the training data.
    pub fn data_hash(&self) -> &str {
        &self.data_hash
    }

    /// Number of parameters (grid features + MLP weights and biases).
    pub fn param_count(&self) -> usize {
        self.net.features.len() + self.net.mlp_param_count()
    }

    /// Fraction of grid cells that are known (trained), 0..1.
    pub fn known_fraction(&self) -> f64 {
        let g = &self.net.geom;
        let cells = (g.nx - 1) * (g.ny - 1);
        self.known.iter().filter(|k| **k).count() as f64 / cells.max(1) as f64
    }

    /// Signed distance (metres) at map-frame point (x, y).
    pub fn sdf(&self, x: f32, y: f32) -> f32 {
        let mut s = [0.0];
        self.sdf_batch(&[x], &[y], &mut s);
        s[0]
    }

    /// Projective signed distance (metres) at (x, y) along the map-frame ray
    /// direction `angle` (radians).
    pub fn psdf(&self, x: f32, y: f32, angle: f32) -> f32 {
        let mut s = [0.0];
        let mut p = [0.0];
        self.query_batch(&[x], &[y], &[angle], &mut s, &mut p);
        p[0]
    }

    /// Batched query, structure of arrays. All slices have the same length
    /// (panics otherwise: a programming error). `xs`, `ys` are map-frame
    /// points (metres), `angles` map-frame ray directions (radians); outputs
    /// are SDF and PSDF in metres. Unknown points, and queries with a
    /// non-finite angle, give [`UNKNOWN_DISTANCE`]. Parallel over chunks;
    /// results do not depend on the thread count.
    pub fn query_batch(
        &self,
        xs: &[f32],
        ys: &[f32],
        angles: &[f32],
        sdf: &mut [f32],
        psdf: &mut [f32],
    ) {
        self.run_query(xs, ys, Some(angles), sdf, Some(psdf));
    }

    /// Truncated batched query for likelihoods whose per-beam cost saturates
    /// at `tau` (metres): the SDF branch runs for every point, the PSDF
    /// branch only for the known points with `|sdf| < tau` (the survivors are
    /// packed into full SIMD groups, so the PSDF cost scales with their
    /// number). Same inputs and frames as [`Enm::query_batch`].
    ///
    /// Outputs, metres: `sdf` as [`Enm::query_batch`]; `psdf` as
    /// [`Enm::query_batch`] where it was computed, `NaN` for known points
    /// with `|sdf| >= tau` (or a NaN SDF), and [`UNKNOWN_DISTANCE`] for both
    /// outputs of unknown points and non-finite angles. Computed values are
    /// bit-identical to [`Enm::query_batch`]; `tau = +inf` computes every
    /// PSDF. Panics if the slices differ in length. Parallel over chunks;
    /// results do not depend on the thread count.
    pub fn query_batch_truncated(
        &self,
        xs: &[f32],
        ys: &[f32],
        angles: &[f32],
        tau: f32,
        sdf: &mut [f32],
        psdf: &mut [f32],
    ) {
        let (net, paper, known) = (&self.net, self.paper.as_deref(), &self.known);
        query::query_truncated(net, paper, known, xs, ys, angles, tau, sdf, psdf);
    }

    /// Batched SDF-only query (used e.g. to sample free space), metres.
    pub fn sdf_batch(&self, xs: &[f32], ys: &[f32], sdf: &mut [f32]) {
        self.run_query(xs, ys, None, sdf, None);
    }

    /// [`query::query`] with this map's network and kernels: SDF (metres)
    /// into `sdf`, and with `angles` (radians) PSDF into `psdf`.
    fn run_query(
        &self,
        xs: &[f32],
        ys: &[f32],
        angles: Option<&[f32]>,
        sdf: &mut [f32],
        psdf: Option<&mut [f32]>,
    ) {
        let (net, paper, known) = (&self.net, self.paper.as_deref(), &self.known);
        query::query(net, paper, known, xs, ys, angles, sdf, psdf);
    }

    /// The level (metres) at which the learned SDF flattens out in open
    /// space: the 99th percentile of the SDF over the known points of a
    /// regular 256 x 256 grid over [`Enm::bounds`]. Training supervises the
    /// SDF as a distance only within the truncation band around surfaces;
    /// farther out it only learns "free" (a BCE target), so the SDF rises
    /// with the distance to the nearest surface up to about this level and
    /// stays there (measured on the shipped worlds' models: 0.39 to 0.46 m).
    /// `None` when no sampled point is known. A deterministic function of
    /// the model (about 65,000 SDF queries).
    pub fn sdf_plateau(&self) -> Option<f32> {
        let mut known = self.known_sdf_probe();
        if known.is_empty() {
            return None;
        }
        known.sort_unstable_by(f32::total_cmp);
        Some(known[(known.len() - 1) * 99 / 100])
    }

    /// Points per axis of [`Enm::known_sdf_probe`].
    pub const SDF_PROBE: usize = 256;

    /// The SDF (metres) at the known points among the centres of a regular
    /// [`Enm::SDF_PROBE`] x [`Enm::SDF_PROBE`] lattice over [`Enm::bounds`],
    /// x-major: a deterministic sample of the map (about 65,000 queries).
    pub fn known_sdf_probe(&self) -> Vec<f32> {
        const N: usize = Enm::SDF_PROBE;
        let [x0, y0, x1, y1] = self.bounds();
        let (mut xs, mut ys) = (Vec::with_capacity(N * N), Vec::with_capacity(N * N));
        for i in 0..N {
            for j in 0..N {
                xs.push(x0 + (x1 - x0) * (i as f32 + 0.5) / N as f32);
                ys.push(y0 + (y1 - y0) * (j as f32 + 0.5) / N as f32);
            }
        }
        let mut sdf = vec![0.0f32; N * N];
        self.sdf_batch(&xs, &ys, &mut sdf);
        sdf.into_iter()
            .filter(|s| s.is_finite() && *s < UNKNOWN_DISTANCE)
            .collect()
    }

    /// Plain scalar reference of one query `(sdf, psdf)` (metres), for tests
    /// and validation of the batched kernels (agrees within 1e-5).
    pub fn query_reference(&self, x: f32, y: f32, angle: f32) -> (f32, f32) {
        query::reference(&self.net, x, y, angle)
    }

    /// Whether the specialized paper-size kernel is used, with its direction
    /// table's interval count and measured relative error.
    pub fn paper_kernel_stats(&self) -> Option<(usize, f64)> {
        self.paper.as_ref().map(|f| f.table_stats())
    }

    /// Map-frame bounds of the feature grid: (min_x, min_y, max_x, max_y), metres.
    pub fn bounds(&self) -> [f32; 4] {
        self.net.geom.bounds()
    }
}
