//! Where particles may be placed: global initialization and the random
//! particles of augmented MCL are drawn uniformly from free space.

use std::sync::Arc;

use enm::Enm;

use crate::Pose2;
use crate::error::MclError;
use crate::grid::{DistanceField, GridMap};
use crate::rng::{McRng, uniform, uniform_in};

/// A region of the `map` frame in which the robot can be.
pub trait FreeSpace: Send + Sync {
    /// Bounding box [min_x, min_y, max_x, max_y], metres, map frame.
    fn bounds(&self) -> [f64; 4];
    /// For each map-frame point (`xs[i]`, `ys[i]`) (metres) writes whether it is
    /// free. All slices have the same length.
    fn free_batch(&self, xs: &[f64], ys: &[f64], out: &mut [bool]);
    /// The error when `attempts` candidates inside the bounds were all
    /// rejected. The default blames the map ([`MclError::NoFreeSpace`]);
    /// samplers that know better say why.
    fn no_free_space(&self, attempts: usize) -> MclError {
        MclError::NoFreeSpace {
            attempts,
            bounds: self.bounds(),
        }
    }
}

/// Candidates drawn per rejection-sampling round.
const BATCH: usize = 4096;

/// Draws `n` map-frame poses uniformly over free space (rejection sampling in
/// the bounds) with yaw uniform in [-pi, pi). Candidates come from `rng` in a
/// fixed order, so the result depends only on the RNG state. Fails with
/// [`FreeSpace::no_free_space`] (for an ENM: [`MclError::EnmNoFreeSpace`],
/// naming the model's SDF range) if nothing is accepted after a million
/// candidates or if acceptance is too rare to finish.
pub fn sample_free_space(
    free: &dyn FreeSpace,
    n: usize,
    rng: &mut McRng,
) -> Result<Vec<Pose2>, MclError> {
    let b = free.bounds();
    let bounds_ok = b.iter().all(|v| v.is_finite()) && b[2] > b[0] && b[3] > b[1];
    if !bounds_ok {
        return Err(MclError::NoFreeSpace {
            attempts: 0,
            bounds: b,
        });
    }
    let limit = 1_000_000usize.saturating_add(n.saturating_mul(10_000));
    let mut out = Vec::with_capacity(n);
    let mut xs = vec![0.0; BATCH];
    let mut ys = vec![0.0; BATCH];
    let mut ok = vec![false; BATCH];
    let mut attempts = 0usize;
    while out.len() < n {
        if attempts >= limit || (attempts >= 1_000_000 && out.is_empty()) {
            return Err(free.no_free_space(attempts));
        }
        for i in 0..BATCH {
            xs[i] = uniform_in(rng, b[0], b[2]);
            ys[i] = uniform_in(rng, b[1], b[3]);
        }
        free.free_batch(&xs, &ys, &mut ok);
        attempts += BATCH;
        for i in 0..BATCH {
            if ok[i] && out.len() < n {
                let yaw = -std::f64::consts::PI + 2.0 * std::f64::consts::PI * uniform(rng);
                out.push(Pose2::new(xs[i], ys[i], yaw));
            }
        }
    }
    Ok(out)
}

/// Free space of an ENM: points where `min_sdf < SDF < max_sdf` (paper:
/// 0.35 m < SDF < 1.0 m, which also rejects unknown space, predicted as 5 m),
/// inside the feature grid's bounds.
#[derive(Clone, Debug)]
pub struct EnmFreeSpace {
    enm: Arc<Enm>,
    /// Lower SDF bound, metres.
    pub min_sdf: f32,
    /// Upper SDF bound, metres.
    pub max_sdf: f32,
}

impl EnmFreeSpace {
    /// The paper's band 0.35 m < SDF < 1.0 m.
    pub fn new(enm: Arc<Enm>) -> Self {
        Self {
            enm,
            min_sdf: 0.35,
            max_sdf: 1.0,
        }
    }
}

impl FreeSpace for EnmFreeSpace {
    fn bounds(&self) -> [f64; 4] {
        self.enm.bounds().map(|v| v as f64)
    }

    /// [`MclError::EnmNoFreeSpace`] with the largest known SDF over a
    /// 256 x 256 probe of the grid (a deterministic function of the model).
    fn no_free_space(&self, attempts: usize) -> MclError {
        let n = Enm::SDF_PROBE;
        let known = self.enm.known_sdf_probe();
        MclError::EnmNoFreeSpace {
            attempts,
            bounds: self.bounds(),
            min_sdf: self.min_sdf,
            max_sdf: self.max_sdf,
            probe: n,
            largest_sdf: known.iter().copied().reduce(f32::max),
            known_fraction: known.len() as f64 / (n * n) as f64,
        }
    }

    fn free_batch(&self, xs: &[f64], ys: &[f64], out: &mut [bool]) {
        let qx: Vec<f32> = xs.iter().map(|&v| v as f32).collect();
        let qy: Vec<f32> = ys.iter().map(|&v| v as f32).collect();
        let mut s = vec![0f32; xs.len()];
        self.enm.sdf_batch(&qx, &qy, &mut s);
        for (o, &d) in out.iter_mut().zip(&s) {
            *o = d > self.min_sdf && d < self.max_sdf;
        }
    }
}

/// Free cells of an occupancy grid (value 0..=25) at least `clearance`
/// metres (centre to centre) from every occupied cell.
#[derive(Clone, Debug)]
pub struct GridFreeSpace {
    grid: GridMap,
    field: DistanceField,
    /// Minimum distance to the nearest occupied cell, metres.
    pub clearance: f64,
}

impl GridFreeSpace {
    /// Free space of `grid` with a clearance (metres) from occupied cells.
    pub fn new(grid: GridMap, clearance: f64) -> Result<Self, MclError> {
        if !(clearance.is_finite() && clearance >= 0.0) {
            return Err(MclError::InvalidConfig(format!(
                "free-space clearance {clearance} must be >= 0 metres"
            )));
        }
        let field = DistanceField::new(&grid, clearance.max(grid.resolution) + grid.resolution)?;
        Ok(Self {
            grid,
            field,
            clearance,
        })
    }
}

impl FreeSpace for GridFreeSpace {
    fn bounds(&self) -> [f64; 4] {
        self.grid.bounds()
    }

    fn free_batch(&self, xs: &[f64], ys: &[f64], out: &mut [bool]) {
        for i in 0..xs.len() {
            out[i] = match self.grid.cell_of(xs[i], ys[i]) {
                Some((ci, cj)) => {
                    GridMap::is_free_value(self.grid.value(ci, cj))
                        && self.field.cell(ci, cj) >= self.clearance
                }
                None => false,
            };
        }
    }
}

/// Map-frame point predicate: true where the robot may be.
pub type FreePredicate = Arc<dyn Fn(f64, f64) -> bool + Send + Sync>;

/// Free space given by a predicate and a bounding box (for example
/// `sdf(x, y) > 0.35` on the simulator's exact SDF).
#[derive(Clone)]
pub struct FnFreeSpace {
    bounds: [f64; 4],
    pred: FreePredicate,
}

impl FnFreeSpace {
    /// `bounds` = [min_x, min_y, max_x, max_y], metres.
    pub fn new(bounds: [f64; 4], pred: FreePredicate) -> Self {
        Self { bounds, pred }
    }
}

impl std::fmt::Debug for FnFreeSpace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FnFreeSpace")
            .field("bounds", &self.bounds)
            .finish_non_exhaustive()
    }
}

impl FreeSpace for FnFreeSpace {
    fn bounds(&self) -> [f64; 4] {
        self.bounds
    }

    fn free_batch(&self, xs: &[f64], ys: &[f64], out: &mut [bool]) {
        for i in 0..xs.len() {
            out[i] = (self.pred)(xs[i], ys[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_from_seed;
    use enm::ModelConfig;
    use enm::net::{GridGeom, Network};

    /// A 4 m x 3 m ENM (paper sizes) that predicts `sdf` metres everywhere
    /// in its grid: every corner has features, the MLP weights are zero and
    /// the SDF head's bias is `sdf`. `known = false` leaves the grid empty
    /// (unknown everywhere).
    fn flat_model(sdf: f32, known: bool) -> Arc<Enm> {
        let config = ModelConfig::default();
        let geom = GridGeom::new([0.0, 0.0], 0.1, 41, 31);
        let mut net = Network::<f32>::zeros(config.shape(), geom, 1e-5);
        if known {
            for (k, v) in net.features.iter_mut().enumerate() {
                *v = (k % 4) as f32;
            }
        }
        net.sdf_head.b[0] = sdf;
        Arc::new(Enm::from_network(config, net, String::new(), String::new()))
    }

    #[test]
    fn an_enm_that_never_reaches_the_free_band_is_blamed_with_its_largest_sdf() {
        let free = EnmFreeSpace::new(flat_model(0.12, true));
        let e = sample_free_space(&free, 10, &mut rng_from_seed(1)).unwrap_err();
        match &e {
            MclError::EnmNoFreeSpace {
                largest_sdf: Some(s),
                known_fraction,
                ..
            } => {
                assert!((s - 0.12).abs() < 1e-4, "{e}");
                assert!(*known_fraction > 0.9, "{e}");
            }
            other => panic!("expected EnmNoFreeSpace, got {other:?}"),
        }
        let msg = e.to_string();
        for needle in [
            "ENM",
            "0.35..1 m",
            "largest known SDF 0.120 m",
            "train longer",
            "mapping run",
        ] {
            assert!(msg.contains(needle), "expected `{needle}` in: {msg}");
        }
        assert!(!msg.contains("check that the map has free cells"), "{msg}");
    }

    #[test]
    fn an_enm_with_no_known_space_says_so() {
        let free = EnmFreeSpace::new(flat_model(0.5, false));
        let e = sample_free_space(&free, 10, &mut rng_from_seed(1)).unwrap_err();
        assert!(
            matches!(
                e,
                MclError::EnmNoFreeSpace {
                    largest_sdf: None,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("no point is known"), "{e}");
    }

    #[test]
    fn an_enm_inside_the_band_gives_poses_in_its_grid() {
        let free = EnmFreeSpace::new(flat_model(0.5, true));
        let poses = sample_free_space(&free, 50, &mut rng_from_seed(1)).unwrap();
        assert_eq!(poses.len(), 50);
        assert!(
            poses
                .iter()
                .all(|p| (0.0..=4.0).contains(&p.x) && (0.0..=3.0).contains(&p.y))
        );
    }

    #[test]
    fn other_samplers_still_blame_the_map() {
        let none = FnFreeSpace::new([0.0, 0.0, 1.0, 1.0], Arc::new(|_, _| false));
        let e = sample_free_space(&none, 1, &mut rng_from_seed(1)).unwrap_err();
        assert!(matches!(e, MclError::NoFreeSpace { .. }), "{e}");
    }
}
